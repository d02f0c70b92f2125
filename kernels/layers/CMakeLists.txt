# Composite layers of DSLO: arrays and weights in, arrays out; no files, no network wiring.
add_library(dslo_layers STATIC
  dense.cpp
  set_abstraction.cpp
  cost_volume.cpp
  set_upconv.cpp
  recurrent.cpp
  pose_head.cpp
  grid_knn.cpp)
add_library(dslo::layers ALIAS dslo_layers)
target_include_directories(dslo_layers PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
# EIGEN_DONT_PARALLELIZE: the layers parallelise over fixed row blocks themselves, so Eigen must
# not open its own OpenMP regions (thread-count-independent results, no hidden thread use).
target_compile_definitions(dslo_layers PUBLIC EIGEN_DONT_PARALLELIZE)
target_link_libraries(dslo_layers PUBLIC dslo_kernels Eigen3::Eigen OpenMP::OpenMP_CXX PRIVATE dslo_warnings dslo_arch)
target_compile_options(dslo_layers PRIVATE -O3)
# GCC 12 reports -Wmaybe-uninitialized inside its own avx512fintrin.h when Eigen's packet code is
# inlined here (a known false positive); keep the rest of the warnings.
set_source_files_properties(dense.cpp PROPERTIES COMPILE_OPTIONS "-Wno-maybe-uninitialized")
# The grid kNN selects neighbours: its distances must round like the reference (no FMA).
set_source_files_properties(grid_knn.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
# The softmax loops call exp_nonpositive(), whose float -> int conversion GCC keeps scalar while
# FP traps are honoured; values are unchanged by this flag, only trap semantics.
set_source_files_properties(cost_volume.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")
