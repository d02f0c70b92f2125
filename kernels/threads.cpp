#include <omp.h>

#include "kernels/types.hpp"

namespace dslo::kernels {

int resolve_threads(int num_threads) {
  return num_threads > 0 ? num_threads : omp_get_max_threads();
}

}  // namespace dslo::kernels
