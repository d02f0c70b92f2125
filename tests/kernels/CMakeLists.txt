# Every kernel of dslo_kernels against its plain reference (kernels/README.md).
add_executable(dslo_kernel_tests
  test_fps.cpp
  test_knn.cpp
  test_gather.cpp
  test_dense.cpp
  test_reduce.cpp
  test_quaternion.cpp
  test_batchnorm.cpp
  test_golden.cpp)
target_link_libraries(dslo_kernel_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings Threads::Threads
  nlohmann_json::nlohmann_json)
# The hand-written expectations of these files compute squared distances and |q - p| with the
# selecting kernels' rounding (kernels/distance.hpp): no FMA contraction, like the kernels.
set_source_files_properties(test_knn.cpp test_gather.cpp test_golden.cpp
  PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# The PyTorch reference's golden vectors (tests/data/README.md).
target_compile_definitions(dslo_kernel_tests PRIVATE DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data")
catch_discover_tests(dslo_kernel_tests TEST_PREFIX "kernels.")

# Allocation counting replaces the global operator new and delete: its own binary.
add_executable(dslo_kernel_alloc_tests test_no_alloc.cpp)
target_link_libraries(dslo_kernel_alloc_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings)
catch_discover_tests(dslo_kernel_alloc_tests TEST_PREFIX "kernels.")
