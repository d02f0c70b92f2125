# Composite layers of DSLO: arrays and weights in, arrays out; no files, no network wiring. Every
# one is built from the kernels of dslo_kernels (dense, gather, reduce).
add_library(dslo_layers STATIC
  set_abstraction.cpp
  cost_volume.cpp
  set_upconv.cpp
  recurrent.cpp
  pose_head.cpp)
target_link_libraries(dslo_layers PUBLIC dslo_kernels PRIVATE dslo_warnings)
target_compile_options(dslo_layers PRIVATE -O3)
# The LSTM's tanh_fast() loop (kernels/fast_exp.hpp) vectorises only without FP trap semantics.
set_source_files_properties(recurrent.cpp PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")
