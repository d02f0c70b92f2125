# dslo_kernels: math on arrays (no network knowledge). See the headers for shapes and contracts.
add_library(dslo_kernels STATIC
  threads.cpp
  dense.cpp
  narrow_mlp.cpp
  fps.cpp
  knn.cpp
  ball_query.cpp
  gather.cpp
  reduce.cpp
  quaternion.cpp
  batchnorm.cpp)

# The selecting kernels (and the geometry/warps that feed them) must round exactly like the
# PyTorch reference: no FMA contraction (docs/layer_graph.md "Numeric conventions").
set_source_files_properties(fps.cpp knn.cpp ball_query.cpp gather.cpp quaternion.cpp
  PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# The softmax loops call exp_nonpositive(), the activations sigmoid_fast() / tanh_fast()
# (fast_exp.hpp), whose float -> int conversion GCC keeps scalar while FP traps are honoured;
# values are unchanged by this flag, only trap semantics.
set_source_files_properties(reduce.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")
# The trainer's BatchNorm + ReLU recomputes the forward's ReLU mask in its backward: both must
# round x * scale + shift alike.
set_source_files_properties(batchnorm.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# GCC 12 reports -Wmaybe-uninitialized inside its own avx512fintrin.h when Eigen's packet code is
# inlined here (a known false positive); keep the rest of the warnings.
set_source_files_properties(dense.cpp PROPERTIES COMPILE_OPTIONS
  "-Wno-maybe-uninitialized;-fno-trapping-math")

# Eigen never threads by itself: the kernels parallelise over fixed row blocks (results
# independent of the thread count). PUBLIC, so that every translation unit of a program
# instantiates Eigen's products the same way (one definition of each template).
target_compile_definitions(dslo_kernels PUBLIC EIGEN_DONT_PARALLELIZE)

# `#include "kernels/fps.hpp"` from the repository root.
target_include_directories(dslo_kernels PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(dslo_kernels
  PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX dslo_arch
  PRIVATE dslo_warnings)
target_compile_options(dslo_kernels PRIVATE -O3)
# libxsmm (root CMakeLists.txt: DSLO_PRODUCT): only dense.cpp's product() calls it. Linked
# PRIVATE: a static library passes the archives on to whatever links it (libdslo.so, the tests,
# the Python extension), never to the installed package.
if(DSLO_PRODUCT STREQUAL "libxsmm")
  target_compile_definitions(dslo_kernels PRIVATE DSLO_HAVE_LIBXSMM=1)
  target_include_directories(dslo_kernels SYSTEM PRIVATE ${DSLO_XSMM_INCLUDE})
  target_link_libraries(dslo_kernels PRIVATE ${DSLO_XSMM_LIB} ${DSLO_XSMM_NOBLAS_LIB}
                                             Threads::Threads ${CMAKE_DL_LIBS} m)
endif()

# Composite layers: arrays and weights in, arrays out, built from the kernels above.
add_subdirectory(layers)
