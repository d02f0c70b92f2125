# The benchmarks, in one place; their recorded results are in results/ (RESULTS.md).
# Kernel micro-benchmarks: dslo_kernel_bench [--threads N] [--budget S] [--quick]
add_executable(dslo_kernel_bench kernel_bench.cpp)
target_link_libraries(dslo_kernel_bench PRIVATE dslo_kernels dslo_warnings)

# The stream benchmark (a tool users run: tools/README.md): per-stage latency of dslo::Odometry,
# the paper's schedules side by side, FLOP rate, peak RSS. It uses the tools' libraries.
if(DSLO_BUILD_TOOLS)
  # The matrix products a frame executes, from the layer table (frame_gemms), and their rate on
  # this machine through the engine's own product (gemm_rate): dslo_bench's FLOPs and bound
  # (issue 15), tested in tests/tools (test_frame_gemms).
  add_library(dslo_bench_gemms STATIC frame_gemms.cpp gemm_rate.cpp)
  target_include_directories(dslo_bench_gemms PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(dslo_bench_gemms PUBLIC dslo_internal dslo_tool_util dslo_arch
                                         PRIVATE dslo_warnings)
  target_compile_options(dslo_bench_gemms PRIVATE -O3)

  add_executable(dslo_bench dslo_bench.cpp)
  target_link_libraries(dslo_bench PRIVATE dslo dslo_bench_gemms dslo_synth_lib dslo_tool_util
                                           dslo_cli nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX
                                           dslo_arch dslo_warnings)
  target_include_directories(dslo_bench PRIVATE ${PROJECT_BINARY_DIR}/include)  # dslo/version.hpp
  # The default model of this source tree (see dslo_run --help).
  get_filename_component(DSLO_SOURCE_MODELS_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../models ABSOLUTE)
  target_compile_definitions(dslo_bench PRIVATE DSLO_SOURCE_MODELS_DIR="${DSLO_SOURCE_MODELS_DIR}")
  set_target_properties(dslo_bench PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
  install(TARGETS dslo_bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endif()

# Small-matrix GEMM libraries against Eigen at the frame's product shapes (issue 15, PROFILE.md
# section 9): dslo_gemm_libs, a comparison built only where oneDNN (Debian's libdnnl-dev) or
# libxsmm (libxsmm-dev) is found; nothing is required. The library itself links libxsmm where
# found (DSLO_WITH_LIBXSMM, PROFILE.md section 10), never oneDNN.
if(DSLO_BUILD_TOOLS)
  find_path(DSLO_DNNL_INCLUDE oneapi/dnnl/dnnl.hpp)
  find_library(DSLO_DNNL_LIB dnnl)
  find_path(DSLO_XSMM_INCLUDE libxsmm.h)
  find_library(DSLO_XSMM_LIB NAMES libxsmm.a xsmm)
  find_library(DSLO_XSMM_NOBLAS_LIB NAMES libxsmmnoblas.a xsmmnoblas)
  set(gemm_libs_defs)
  set(gemm_libs_links)
  set(gemm_libs_includes)  # only the found ones: a NOTFOUND include directory fails the generate step
  if(DSLO_DNNL_INCLUDE AND DSLO_DNNL_LIB)
    list(APPEND gemm_libs_defs DSLO_HAVE_DNNL=1)
    list(APPEND gemm_libs_links ${DSLO_DNNL_LIB})
    list(APPEND gemm_libs_includes ${DSLO_DNNL_INCLUDE})
  endif()
  if(DSLO_XSMM_INCLUDE AND DSLO_XSMM_LIB AND DSLO_XSMM_NOBLAS_LIB)
    list(APPEND gemm_libs_defs DSLO_HAVE_XSMM=1)
    list(APPEND gemm_libs_links ${DSLO_XSMM_LIB} ${DSLO_XSMM_NOBLAS_LIB} ${CMAKE_DL_LIBS} m)
    list(APPEND gemm_libs_includes ${DSLO_XSMM_INCLUDE})
  endif()
  if(gemm_libs_defs)
    find_package(Threads REQUIRED)
    # The allocation counter of the tests (malloc and operator new interposed for the process).
    add_executable(dslo_gemm_libs gemm_libs.cpp ${PROJECT_SOURCE_DIR}/tests/alloc_counter.cpp)
    target_include_directories(dslo_gemm_libs PRIVATE ${PROJECT_SOURCE_DIR}/tests)
    target_include_directories(dslo_gemm_libs SYSTEM PRIVATE ${gemm_libs_includes})
    target_compile_definitions(dslo_gemm_libs PRIVATE ${gemm_libs_defs}
      DSLO_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
    target_link_libraries(dslo_gemm_libs PRIVATE dslo dslo_bench_gemms dslo_kernels
                                                 OpenMP::OpenMP_CXX ${gemm_libs_links}
                                                 Threads::Threads dslo_arch dslo_warnings)
    target_compile_options(dslo_gemm_libs PRIVATE -O3)
  endif()
endif()

# The refinement's voxel hash against PCL's search, voxel grid and GICP (docs/refinement.md,
# "Map search"): a comparison, built only where PCL's libraries are found; the library never
# needs PCL. (Found by hand: PCLConfig with these components pulls in VTK's targets a second
# time, which CMake refuses.)
if(DSLO_WITH_PCL AND DSLO_BUILD_TOOLS)  # it reads sequences with the tools' dslo_io
  find_path(DSLO_PCL_INCLUDE pcl/registration/gicp.h PATH_SUFFIXES pcl-1.15 pcl-1.14 pcl-1.13 pcl-1.12)
  set(pcl_libs)
  foreach(part common kdtree search filters registration)
    find_library(DSLO_PCL_${part} pcl_${part})
    list(APPEND pcl_libs ${DSLO_PCL_${part}})
  endforeach()
  if(DSLO_PCL_INCLUDE AND DSLO_PCL_common AND DSLO_PCL_kdtree AND DSLO_PCL_search AND
     DSLO_PCL_filters AND DSLO_PCL_registration)
    add_executable(dslo_refine_pcl_bench refine_pcl_bench.cpp)
    target_include_directories(dslo_refine_pcl_bench SYSTEM PRIVATE ${DSLO_PCL_INCLUDE})
    target_link_libraries(dslo_refine_pcl_bench PRIVATE dslo_refine dslo_io ${pcl_libs} dslo_arch)
    target_compile_options(dslo_refine_pcl_bench PRIVATE -O3 -Wno-maybe-uninitialized)
  endif()
endif()
