#pragma once
// Helpers shared by the kernel sources; not part of the kernels' API.
#include "kernels/gather.hpp"

namespace dslo::kernels {

/// Throws std::invalid_argument naming `what` unless every part lies inside [0, total_width),
/// has a valid stride and data, no two parts overlap, and per-neighbour parts come with indices.
/// Allocation-free unless it throws.
void check_parts(const InputPart* parts, int num_parts, int total_width, bool have_idx,
                 const char* what);

}  // namespace dslo::kernels
