add_executable(dslo_kernel_tests
  test_fps.cpp
  test_knn.cpp
  test_gather.cpp
  test_mlp.cpp
  test_reduce.cpp
  test_quaternion.cpp)
target_link_libraries(dslo_kernel_tests PRIVATE dslo_kernels dslo_catch_main dslo_warnings)
catch_discover_tests(dslo_kernel_tests TEST_PREFIX "kernels: ")
