add_executable(dslo_kernel_tests
  test_fps.cpp
  test_knn.cpp
  test_gather.cpp
  test_mlp.cpp
  test_reduce.cpp
  test_quaternion.cpp
  test_golden.cpp)
target_link_libraries(dslo_kernel_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings
  nlohmann_json::nlohmann_json)
# The PyTorch reference's golden vectors (tests/data/README.md).
target_compile_definitions(dslo_kernel_tests PRIVATE DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
catch_discover_tests(dslo_kernel_tests TEST_PREFIX "kernels.")

# Allocation counting replaces the global operator new: its own binary.
add_executable(dslo_kernel_alloc_tests test_no_alloc.cpp)
target_link_libraries(dslo_kernel_alloc_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings)
catch_discover_tests(dslo_kernel_alloc_tests TEST_PREFIX "kernels.")
