# Kernel micro-benchmarks (not tests): bench/dslo_kernel_bench [--threads N] [--budget S] [--quick]
add_executable(dslo_kernel_bench kernel_bench.cpp)
target_link_libraries(dslo_kernel_bench PRIVATE dslo_kernels dslo_warnings)
# The engine's own grid kNN (kernels/layers) runs in the same harness as a competitor when built.
if(TARGET dslo_layers)
  target_link_libraries(dslo_kernel_bench PRIVATE dslo_layers)
  target_compile_definitions(dslo_kernel_bench PRIVATE DSLO_BENCH_HAVE_GRID_KNN=1)
endif()
