# libdslo's examples, built against an INSTALLED libdslo as a robot stack's project would be:
#   cmake --install build --prefix P
#   cmake -S examples -B build-examples -DCMAKE_PREFIX_PATH=P && cmake --build build-examples
# (tests/engine/consumer/run.cmake builds and runs them this way: ctest engine.install_consumer.)
cmake_minimum_required(VERSION 3.18)
project(dslo_examples CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(dslo 0.1 CONFIG REQUIRED)

# A LiDAR odometry component of a robot stack: scans in as PointCloud2-like messages, the pose
# out as odom -> base_link (docs/ros2.md explains the frames).
add_executable(robot_odometry robot_odometry.cpp)
target_link_libraries(robot_odometry PRIVATE dslo::dslo)
target_compile_definitions(robot_odometry PRIVATE DSLO_DEFAULT_MODEL="${DSLO_DEFAULT_MODEL}")
