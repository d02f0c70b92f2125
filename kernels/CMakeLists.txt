# dslo_kernels: math on arrays (no network knowledge). See the headers for shapes and contracts.
add_library(dslo_kernels STATIC
  threads.cpp
  fps.cpp
  knn.cpp
  kdtree.cpp
  gather.cpp
  mlp.cpp
  reduce.cpp
  quaternion.cpp)

# The selecting kernels (and the geometry/warps that feed them) must round exactly like the
# PyTorch reference: no FMA contraction (docs/layer_graph.md "Numeric conventions").
# (knn.cpp gets it below, together with its warning exception.)
set_source_files_properties(fps.cpp kdtree.cpp gather.cpp quaternion.cpp
  PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")

# GCC 12 reports false positives from inside third-party headers once they are inlined into
# our code (system-header suppression does not cover inlined middle-end warnings): Eigen's
# AVX-512 GEMM packing (-Wmaybe-uninitialized) and FLANN's tree (-Wnull-dereference).
set_source_files_properties(mlp.cpp PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
set_source_files_properties(knn.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-Wno-null-dereference")

# Eigen never threads by itself: the kernels parallelise over fixed row blocks (results
# independent of the thread count). PUBLIC, as dslo_layers does, so that every translation unit
# of a program instantiates Eigen's products the same way (one definition of each template).
target_compile_definitions(dslo_kernels PUBLIC EIGEN_DONT_PARALLELIZE)

# `#include "kernels/fps.hpp"` from the repository root.
target_include_directories(dslo_kernels PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(dslo_kernels
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX dslo_arch
  PRIVATE flann::flann_cpp dslo_warnings)
