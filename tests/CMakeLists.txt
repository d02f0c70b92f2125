# One Catch2 main for every test binary; each subfolder owns its tests.
add_library(dslo_catch_main STATIC catch_main.cpp)
target_link_libraries(dslo_catch_main PUBLIC Catch2::Catch2)
include(Catch)

foreach(part kernels layers engine tools)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${part}/CMakeLists.txt)
    add_subdirectory(${part})
  endif()
endforeach()
