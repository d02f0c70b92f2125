# The composite layers (kernels/layers) against naive references on the concatenated inputs.
add_executable(test_layers test_layers.cpp)
target_link_libraries(test_layers PRIVATE dslo_layers dslo_kernels dslo_catch_main dslo_warnings dslo_arch)
target_compile_options(test_layers PRIVATE -Wno-maybe-uninitialized)
catch_discover_tests(test_layers TEST_PREFIX "layers.")
