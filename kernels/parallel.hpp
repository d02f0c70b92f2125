#pragma once
// The one way a kernel opens a parallel region.
//
// parallel_for(count, num_threads, body) calls body(i, thread) for i in [0, count), with a static
// schedule over a team of exactly resolve_threads(num_threads) threads, or on the calling thread
// (thread = 0) when that is 1. Why not a plain `#pragma omp parallel for ... if (...)`: libgomp
// keeps the last team of a thread for reuse only when the next region asks for the same number
// of threads, and it allocates (and frees) a fresh team for every region of one thread. A region
// whose size changed from call to call (an `if` clause, num_threads(min(n, t))) therefore
// allocated on every frame on some hosts. Here a stream's regions all have the same size, so a
// steady-state frame allocates nothing (tests/engine/test_stream.cpp), and a one-thread stream
// never enters the OpenMP runtime at all.
//
// Results must not depend on the thread count: `body` writes only what iteration i owns, and
// per-thread scratch is indexed by `thread` (< resolve_threads(num_threads)).
#include <omp.h>

#include "kernels/types.hpp"

namespace dslo::kernels {

template <typename Body>
void parallel_for(int count, int num_threads, Body&& body) {
  const int threads = resolve_threads(num_threads);
  if (threads <= 1 || count <= 1) {
    for (int i = 0; i < count; ++i) body(i, 0);
    return;
  }
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int i = 0; i < count; ++i) body(i, omp_get_thread_num());
}

}  // namespace dslo::kernels
