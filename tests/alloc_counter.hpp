#pragma once
// Counts every heap allocation of the process: operator new in all its forms and the malloc
// family, libdslo.so's and libgomp's included (under ASan or TSan through the sanitizer's
// allocation hook instead). A test binary that links dslo_test_alloc_counter gets these
// replacements for the whole process; the steady-state "allocates nothing" tests use it.
namespace dslo::test {

/// Zeroes the count and starts counting.
void start_counting_allocations();
/// Stops counting; returns the allocations since start_counting_allocations().
long stop_counting_allocations();

}  // namespace dslo::test
