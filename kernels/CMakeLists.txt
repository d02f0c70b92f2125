# Placeholder until the kernels land: an interface target so the project configures.
add_library(dslo_kernels INTERFACE)
target_include_directories(dslo_kernels INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/..)
