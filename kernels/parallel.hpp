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
//
// Exceptions: an exception that left an OpenMP region would terminate the program, so each
// iteration's exception is caught inside the region and the first one (lowest i among those
// caught; every iteration still runs) is rethrown on the calling thread after it.
#include <omp.h>

#include <exception>

#include "kernels/types.hpp"

namespace dslo::kernels {

template <typename Body>
void parallel_for(int count, int num_threads, Body&& body) {
  const int threads = resolve_threads(num_threads);
  if (threads <= 1 || count <= 1) {
    for (int i = 0; i < count; ++i) body(i, 0);
    return;
  }
  std::exception_ptr first_error;
  int first_failed = count;
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int i = 0; i < count; ++i) {
    try {
      body(i, omp_get_thread_num());
    } catch (...) {
#pragma omp critical(dslo_parallel_for_error)
      if (i < first_failed) {
        first_failed = i;
        first_error = std::current_exception();
      }
    }
  }
  if (first_error) std::rethrow_exception(first_error);
}

}  // namespace dslo::kernels
