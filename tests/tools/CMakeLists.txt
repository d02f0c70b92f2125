# Tests of the tools: the metric and I/O libraries (Catch2) and the command lines (ctest).
# The real KITTI ground truth lives in ../shared beside the repository (CI: <repo>/../shared).
get_filename_component(DSLO_SHARED_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../../../shared ABSOLUTE)

add_executable(test_tools_metrics test_metrics.cpp test_io.cpp test_synth.cpp
                                  test_stats_flops.cpp)
target_link_libraries(test_tools_metrics PRIVATE dslo_metrics dslo_synth_lib dslo_tool_util
                                                 dslo_catch_main dslo_warnings)
target_compile_definitions(test_tools_metrics PRIVATE
  DSLO_SHARED_DIR="${DSLO_SHARED_DIR}")
catch_discover_tests(test_tools_metrics TEST_PREFIX "tools.")

# The PCL adapter against the raw-array push (needs the engine, PCL and the small test model).
if(TARGET dslo_pcl)
  add_executable(test_tools_pcl test_pcl.cpp)
  target_link_libraries(test_tools_pcl PRIVATE dslo_pcl dslo_synth_lib dslo_catch_main dslo_warnings)
  get_filename_component(DSLO_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/../data ABSOLUTE)
  target_compile_definitions(test_tools_pcl PRIVATE DSLO_TEST_DATA_DIR="${DSLO_TEST_DATA_DIR}")
  catch_discover_tests(test_tools_pcl TEST_PREFIX "tools.")
endif()
