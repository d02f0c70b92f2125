# Scan-to-map refinement (docs/refinement.md): downsampling, de-skewing, the voxel map, robust
# registration, and the stage that strings them together. Depends on the kernels (parallel_for)
# and the public headers only; linked into libdslo privately, like the kernels.
add_library(dslo_refine STATIC
  lie.cpp
  voxel_hash.cpp
  downsample.cpp
  deskew.cpp
  voxel_map.cpp
  registration.cpp
  refiner.cpp
  stage.cpp)
target_include_directories(dslo_refine PUBLIC
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/src>
  $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>)
target_link_libraries(dslo_refine PUBLIC dslo_kernels PRIVATE dslo_warnings)
# GCC 12 reports -Wmaybe-uninitialized inside its own avx512fintrin.h when Eigen's fixed-size
# code is inlined (the false positive kernels/CMakeLists.txt names); keep the rest.
target_compile_options(dslo_refine PRIVATE -O3 -Wno-maybe-uninitialized)
