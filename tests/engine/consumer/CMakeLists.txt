# A downstream project: finds the installed libdslo and links dslo::dslo, built with the
# compiler's default flags (no -march=native), as a robot stack would.
cmake_minimum_required(VERSION 3.18)
project(dslo_consumer CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(dslo 0.1 REQUIRED)
add_executable(dslo_consumer main.cpp)
target_link_libraries(dslo_consumer PRIVATE dslo::dslo)
