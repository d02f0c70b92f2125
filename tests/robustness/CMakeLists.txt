# Reliability (issue 10): what bad frames, absurd poses and hostile files do to the engine. The
# tests here must stay fast (each well under a few seconds).
add_executable(test_robustness test_kernels_nonfinite.cpp)
target_link_libraries(test_robustness PRIVATE dslo_internal dslo_catch_main dslo_warnings dslo_arch)
target_compile_definitions(test_robustness PRIVATE
  DSLO_TEST_DATA_DIR="${PROJECT_SOURCE_DIR}/tests/data"
  DSLO_MODELS_DIR="${PROJECT_SOURCE_DIR}/models")
# GCC 12 false positive inside avx512fintrin.h when Eigen's fixed-size code is inlined.
target_compile_options(test_robustness PRIVATE -Wno-maybe-uninitialized)
catch_discover_tests(test_robustness TEST_PREFIX "robustness.")
