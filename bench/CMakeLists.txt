# The benchmarks, in one place; their recorded results are in results/ (RESULTS.md).
# Kernel micro-benchmarks: dslo_kernel_bench [--threads N] [--budget S] [--quick]
add_executable(dslo_kernel_bench kernel_bench.cpp)
target_link_libraries(dslo_kernel_bench PRIVATE dslo_kernels dslo_warnings)

# The stream benchmark (a tool users run: tools/README.md): per-stage latency of dslo::Odometry,
# the paper's schedules side by side, FLOP rate, peak RSS. It uses the tools' libraries.
if(DSLO_BUILD_TOOLS)
  add_executable(dslo_bench dslo_bench.cpp)
  target_link_libraries(dslo_bench PRIVATE dslo dslo_synth_lib dslo_tool_util dslo_cli
                                           nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX
                                           dslo_arch dslo_warnings)
  target_include_directories(dslo_bench PRIVATE ${PROJECT_BINARY_DIR}/include)  # dslo/version.hpp
  # The default model of this source tree (see dslo_run --help).
  get_filename_component(DSLO_SOURCE_MODELS_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../models ABSOLUTE)
  target_compile_definitions(dslo_bench PRIVATE DSLO_SOURCE_MODELS_DIR="${DSLO_SOURCE_MODELS_DIR}")
  set_target_properties(dslo_bench PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
  install(TARGETS dslo_bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()
