#pragma once
// The one squared-distance formula every selecting kernel uses (docs/layer_graph.md, "Numeric
// conventions"): d2 = (dx*dx + dy*dy) + dz*dz with dx = a.x - b.x (query minus point), float32.
//
// This function is inline, so its rounding depends on the flags of the file that includes it:
// call it only from translation units compiled with -ffp-contract=off (every selecting kernel
// in kernels/ is). Code built with contraction must call the kernels instead of this.
namespace dslo::kernels {

inline float squared_distance(const float* a, const float* b) {
  const float dx = a[0] - b[0];
  const float dy = a[1] - b[1];
  const float dz = a[2] - b[2];
  return (dx * dx + dy * dy) + dz * dz;
}

}  // namespace dslo::kernels
