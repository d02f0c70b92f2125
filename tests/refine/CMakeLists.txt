# The scan-to-map refinement (src/refine): each step on synthetic scenes, and its allocation
# count (its own binary: it links the process-wide allocation counter, tests/alloc_counter.hpp).
add_executable(test_refine test_refine.cpp)
target_link_libraries(test_refine PRIVATE dslo_refine dslo_catch_main dslo_warnings)
catch_discover_tests(test_refine TEST_PREFIX "refine.")

add_executable(test_refine_alloc test_refine_alloc.cpp)
target_link_libraries(test_refine_alloc PRIVATE dslo_refine dslo_catch_main dslo_warnings
                                                dslo_test_alloc_counter)
catch_discover_tests(test_refine_alloc TEST_PREFIX "refine.")
# GCC 12 false positive inside avx512fintrin.h when Eigen's fixed-size code is inlined.
target_compile_options(test_refine PRIVATE -Wno-maybe-uninitialized)
target_compile_options(test_refine_alloc PRIVATE -Wno-maybe-uninitialized)
