# Kernel micro-benchmarks (not tests): bench/dslo_kernel_bench [--threads N] [--budget S] [--quick]
add_executable(dslo_kernel_bench kernel_bench.cpp)
target_link_libraries(dslo_kernel_bench PRIVATE dslo_kernels dslo_warnings)
