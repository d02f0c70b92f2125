# A downstream project with PCL: finds the installed libdslo with its pcl component and pushes a
# pcl::PointCloud through dslo::push_cloud, built without -march=native.
cmake_minimum_required(VERSION 3.18)
project(dslo_consumer_pcl CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(dslo 0.1 CONFIG REQUIRED COMPONENTS pcl)
add_executable(dslo_consumer_pcl main.cpp)
target_link_libraries(dslo_consumer_pcl PRIVATE dslo::pcl)
