add_executable(dslo_kernel_tests
  test_fps.cpp
  test_knn.cpp
  test_gather.cpp
  test_mlp.cpp
  test_reduce.cpp
  test_quaternion.cpp)
target_link_libraries(dslo_kernel_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings)
catch_discover_tests(dslo_kernel_tests TEST_PREFIX "kernels.")

# Allocation counting replaces the global operator new: its own binary.
add_executable(dslo_kernel_alloc_tests test_no_alloc.cpp)
target_link_libraries(dslo_kernel_alloc_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings)
catch_discover_tests(dslo_kernel_alloc_tests TEST_PREFIX "kernels.")
