# One Catch2 main for every test binary; each subfolder owns its tests.
add_library(dslo_catch_main STATIC catch_main.cpp)
target_link_libraries(dslo_catch_main PUBLIC Catch2::Catch2)
include(Catch)
# The process-wide allocation counter (alloc_counter.hpp) of the "allocates nothing" tests: an
# object library, so its replacements of malloc and operator new are linked in whole.
add_library(dslo_test_alloc_counter OBJECT alloc_counter.cpp)
target_include_directories(dslo_test_alloc_counter PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(dslo_test_alloc_counter PRIVATE dslo_warnings)

set(parts kernels layers engine robustness refine)
if(DSLO_BUILD_TOOLS)
  list(APPEND parts tools)  # the tool tests drive the tool binaries
endif()
foreach(part ${parts})
  add_subdirectory(${part})
endforeach()
# The fuzz targets' corpus and crash regressions, replayed (fuzz/CMakeLists.txt).
add_subdirectory(${PROJECT_SOURCE_DIR}/fuzz ${PROJECT_BINARY_DIR}/fuzz)

# Style: the line width of .clang-format holds everywhere.
add_test(NAME style.line_width COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/style/line_width.sh ${PROJECT_SOURCE_DIR})
add_test(NAME style.include_graph COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/style/include_graph.sh ${PROJECT_SOURCE_DIR})
