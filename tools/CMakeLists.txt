# The tools people run, and the small libraries they share (kept out of the core library).
#   dslo_io       sequence folders (KITTI or plain), KITTI scans/calib/times, KITTI/TUM
#                 trajectory files, .pcd/.ply writers
#   dslo_scan_io  reading a .bin, .pcd or .ply scan (PCL for the last two, where found)
#   dslo_metrics  the KITTI devkit metric, ATE, RPE, the SVG trajectory plot
#   dslo_cli      argument parsing and the exit-code policy (0 ok, 1 runtime, 2 usage)
#   dslo_tool_util latency statistics, the progress bar
#   dslo_synth_lib the synthetic KITTI-format sequence generator (CLI: dslo_synth)
# dslo_bench (the stream benchmark) lives with the other benchmarks in bench/.

add_library(dslo_io STATIC common/pose_io.cpp common/kitti_io.cpp common/model_path.cpp
                           common/scan_sequence.cpp common/scan_writers.cpp)
target_include_directories(dslo_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/../include)
# dslo_arch is PUBLIC on purpose: fixed-size Eigen types (Matrix4d in PoseList) cross every
# target boundary here, and their alignment follows the instruction set (16 bytes for SSE, 32
# for AVX, 64 for AVX-512): code built for one and memory laid out by the other crash. All tool
# code is built for one instruction set, the engine's.
target_link_libraries(dslo_io PUBLIC Eigen3::Eigen dslo_arch PRIVATE dslo_warnings)

# Reading the scans of a sequence (dslo_io finds them: a KITTI or a plain folder of .bin, .pcd or
# .ply files). .pcd and .ply go through PCL's io library where it is found; without it the
# tools build all the same and refuse those formats with a message saying why. (Found by hand,
# as in bench/: PCLConfig with the io component would pull in VTK's targets a second time.)
add_library(dslo_scan_io STATIC common/scan_io.cpp)
target_link_libraries(dslo_scan_io PUBLIC dslo_io PRIVATE dslo_warnings)
set(DSLO_TOOLS_WITH_PCL 0)
if(DSLO_WITH_PCL)
  find_path(DSLO_PCL_IO_INCLUDE pcl/io/pcd_io.h
            PATH_SUFFIXES pcl-1.15 pcl-1.14 pcl-1.13 pcl-1.12 pcl-1.11 pcl-1.10)
  find_library(DSLO_PCL_IO_LIBRARY pcl_io)
  find_library(DSLO_PCL_COMMON_LIBRARY pcl_common)
  if(DSLO_PCL_IO_INCLUDE AND DSLO_PCL_IO_LIBRARY AND DSLO_PCL_COMMON_LIBRARY)
    set(DSLO_TOOLS_WITH_PCL 1)
    # Not built with dslo_arch: its interface has no Eigen type, and inside it PCL's headers
    # must lay out their Eigen members as PCL's library (built without -march=native) does.
    add_library(dslo_scan_pcl STATIC common/scan_io_pcl.cpp)
    target_include_directories(dslo_scan_pcl SYSTEM PRIVATE ${DSLO_PCL_IO_INCLUDE})
    target_include_directories(dslo_scan_pcl PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/../include)
    target_link_libraries(dslo_scan_pcl PRIVATE Eigen3::Eigen dslo_warnings
                          PUBLIC ${DSLO_PCL_IO_LIBRARY} ${DSLO_PCL_COMMON_LIBRARY})
    target_link_libraries(dslo_scan_io PRIVATE dslo_scan_pcl)
    message(STATUS "dslo: dslo_run reads .pcd and .ply scans (PCL io: ${DSLO_PCL_IO_LIBRARY})")
  else()
    message(STATUS "dslo: PCL's io library not found; dslo_run reads .bin scans only")
  endif()
endif()
target_compile_definitions(dslo_scan_io PRIVATE DSLO_TOOLS_WITH_PCL=${DSLO_TOOLS_WITH_PCL})

add_library(dslo_metrics STATIC common/metrics.cpp common/metrics_json.cpp common/svg_plot.cpp)
target_link_libraries(dslo_metrics PUBLIC dslo_io nlohmann_json::nlohmann_json PRIVATE dslo_warnings)

add_library(dslo_cli STATIC common/cli.cpp)
target_include_directories(dslo_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dslo_cli PUBLIC dslo_arch PRIVATE dslo_warnings)

# Latency statistics and the progress display. (dslo_bench's FLOP count, from the network's
# layer table, is bench/frame_gemms.)
add_library(dslo_tool_util STATIC common/stats.cpp common/progress.cpp)
target_include_directories(dslo_tool_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}
                                                 ${CMAKE_CURRENT_SOURCE_DIR}/../include)
target_link_libraries(dslo_tool_util PUBLIC dslo_arch PRIVATE dslo_warnings)

add_executable(dslo_eval eval/dslo_eval.cpp)
target_link_libraries(dslo_eval PRIVATE dslo_metrics dslo_cli nlohmann_json::nlohmann_json
                                        dslo_warnings)

add_library(dslo_synth_lib STATIC synth/synth.cpp)
target_link_libraries(dslo_synth_lib PUBLIC dslo_io PRIVATE dslo_warnings)

add_executable(dslo_synth synth/dslo_synth.cpp)
target_link_libraries(dslo_synth PRIVATE dslo_synth_lib dslo_cli dslo_warnings)

# ---- Tools on the engine -------------------------------------------------------------------
add_executable(dslo_run run/dslo_run.cpp run/results.cpp)
target_link_libraries(dslo_run PRIVATE dslo dslo_scan_io dslo_metrics dslo_tool_util dslo_cli
                                       dslo_arch nlohmann_json::nlohmann_json dslo_warnings)
# The default model of this source tree (see dslo_run --help).
get_filename_component(DSLO_SOURCE_MODELS_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../models ABSOLUTE)
target_compile_definitions(dslo_run PRIVATE DSLO_SOURCE_MODELS_DIR="${DSLO_SOURCE_MODELS_DIR}")

# Installed beside the library: bin/ finds lib/ through its RPATH, and share/dslo/ holds the
# default model (tools/common/model_path.cpp).
set_target_properties(dslo_run dslo_eval dslo_synth PROPERTIES
  INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
install(TARGETS dslo_run dslo_eval dslo_synth RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
