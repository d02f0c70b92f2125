# libdslo: weights loading, the network bound to its weights, the odometry stream.
# Shared by default so a robot stack links one library (its kernels are linked in privately).
add_library(dslo SHARED
  weights/crc32.cpp
  weights/safetensors.cpp
  weights/weights_file.cpp
  network/layer_graph.cpp
  network/weights.cpp
  network/frame.cpp
  network/preprocess.cpp
  network/network.cpp
  model/model.cpp
  odometry/health.cpp
  odometry/odometry.cpp)
add_library(dslo::dslo ALIAS dslo)
set_target_properties(dslo PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR})

# The sampled points feed FPS and kNN: the transform must round like the reference (no FMA).
set_source_files_properties(network/preprocess.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

target_include_directories(dslo
  PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
    $<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/include>
    $<INSTALL_INTERFACE:include>
  PRIVATE
    ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dslo
  PUBLIC Eigen3::Eigen
  PRIVATE dslo_refine dslo_layers dslo_kernels nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX
          dslo_warnings dslo_arch)
target_compile_options(dslo PRIVATE -O3)
# libxsmm's archives (dslo_kernels' product) stay inside libdslo.so: their symbols are not
# exported, so they are not part of its ABI and never interpose on another copy in a program.
if(DSLO_PRODUCT STREQUAL "libxsmm")
  get_filename_component(xsmm_a ${DSLO_XSMM_LIB} NAME)
  get_filename_component(xsmm_noblas_a ${DSLO_XSMM_NOBLAS_LIB} NAME)
  target_link_options(dslo PRIVATE "LINKER:--exclude-libs,${xsmm_a}:${xsmm_noblas_a}")
endif()

# Internal headers (src/, kernels/) for the engine tests and the benchmark, never installed.
add_library(dslo_internal INTERFACE)
target_include_directories(dslo_internal INTERFACE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR})
target_link_libraries(dslo_internal INTERFACE dslo dslo_refine dslo_layers dslo_kernels
  nlohmann_json::nlohmann_json)

# --- the PCL adapter: dslo::pcl (header-only, include/dslo/pcl.hpp); PCL only here --------------
if(DSLO_WITH_PCL)
  find_package(PCL 1.10 QUIET COMPONENTS common)
  if(PCL_FOUND)
    add_library(dslo_pcl INTERFACE)
    add_library(dslo::pcl ALIAS dslo_pcl)
    set_target_properties(dslo_pcl PROPERTIES EXPORT_NAME pcl)
    # PCL's paths are those of this machine in the build; an installed dslo::pcl gets the
    # consumer's own (dsloConfig.cmake finds PCL and adds them).
    target_include_directories(dslo_pcl SYSTEM INTERFACE "$<BUILD_INTERFACE:${PCL_INCLUDE_DIRS}>")
    target_link_libraries(dslo_pcl INTERFACE dslo "$<BUILD_INTERFACE:${PCL_COMMON_LIBRARIES}>")
  else()
    message(STATUS "dslo: PCL (common) not found; dslo::pcl skipped")
  endif()
endif()

# --- install / export ---------------------------------------------------------------------------
#   find_package(dslo CONFIG REQUIRED [COMPONENTS pcl]), then link dslo::dslo [and dslo::pcl];
#   or pkg-config --cflags --libs dslo. Tools go to bin/ (tools/, bench/), the default model to
#   share/dslo/, where the installed dslo_run and dslo_bench look for it.
include(CMakePackageConfigHelpers)
install(TARGETS dslo EXPORT dsloTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
# Every public header (one a concept), and the generated version header.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/include/dslo DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
  FILES_MATCHING PATTERN "*.hpp")
install(FILES ${PROJECT_BINARY_DIR}/include/dslo/version.hpp
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/dslo)
set(DSLO_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/dslo)
install(EXPORT dsloTargets NAMESPACE dslo:: DESTINATION ${DSLO_CMAKE_DIR})
if(TARGET dslo_pcl)
  install(TARGETS dslo_pcl EXPORT dsloPclTargets)
  install(EXPORT dsloPclTargets NAMESPACE dslo:: DESTINATION ${DSLO_CMAKE_DIR})
endif()
configure_package_config_file(cmake/dsloConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/dsloConfig.cmake
  INSTALL_DESTINATION ${DSLO_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/dsloConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/dsloConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/dsloConfigVersion.cmake
  DESTINATION ${DSLO_CMAKE_DIR})
# pkg-config: the .pc file locates the prefix from its own place, so any --prefix works.
configure_file(cmake/dslo.pc.in ${CMAKE_CURRENT_BINARY_DIR}/dslo.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/dslo.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)
# The default model and its card.
install(FILES ${PROJECT_SOURCE_DIR}/models/dslo_default.safetensors
              ${PROJECT_SOURCE_DIR}/models/MODEL_CARD.md
  DESTINATION ${CMAKE_INSTALL_DATADIR}/dslo)
