#pragma once
// The one way a kernel opens a parallel region.
//
// parallel_region(num_threads, body) runs body(team) on every thread of a team of exactly
// resolve_threads(num_threads) threads, or on the calling thread alone (a team of one, no OpenMP
// call at all) when that is 1. Inside, the work is split statically: team.for_each(count, f)
// runs f(i) for this thread's contiguous share of [0, count), and team.barrier() waits for the
// whole team. A network stage is one region (src/network/network.cpp): its layers' steps are
// for_each calls, with a barrier only where a step reads what other threads wrote.
// parallel_for(count, num_threads, body) is one region of one such step.
//
// Why one fixed team size and not a plain `#pragma omp parallel for ... if (...)`: libgomp keeps
// the last team of a thread for reuse only when the next region asks for the same number of
// threads, and it allocates (and frees) a fresh team for every region of one thread. A region
// whose size changed from call to call (an `if` clause, num_threads(min(n, t))) therefore
// allocated on every frame on some hosts. Here a stream's regions all have the same size, so a
// steady-state frame allocates nothing (tests/engine/test_stream.cpp), and a one-thread team
// never enters the OpenMP runtime at all.
//
// Results must not depend on the thread count: a step writes only what its item i owns, and
// per-thread scratch is indexed by team.rank() (< resolve_threads(num_threads)). The share of
// an item depends only on count and the team: two steps over the same count give each thread
// the same items, so a step that reads only what the same items of an earlier step wrote needs
// no barrier between them.
//
// Exceptions: an exception that left an OpenMP region would terminate the program, and one that
// skipped a barrier would leave the team waiting. So each step catches its items' exceptions;
// after one, the thread that caught it (and, past the next barrier, every thread) skips the
// remaining steps, and the first one (the earliest step, lowest i in it, among those caught) is
// rethrown on the calling thread after the region. The body must not throw outside its steps.
#include <omp.h>

#include <atomic>
#include <exception>
#include <stdexcept>
#include <thread>

#include "kernels/types.hpp"

namespace dslo::kernels {

/// What the threads of one region share: the first exception of its steps.
struct TeamErrors {
  std::atomic<bool> failed{false};
  long long first = -1;  ///< step * 2^31 + item of `error`
  std::exception_ptr error;
};

/// One thread's view of its region's team (see the header comment).
class Team {
 public:
  Team(TeamErrors& errors, int rank, int size) : errors_(&errors), rank_(rank), size_(size) {}

  [[nodiscard]] int rank() const noexcept { return rank_; }
  [[nodiscard]] int size() const noexcept { return size_; }

  /// This thread's share [begin, end) of [0, count): contiguous, the first count % size ranks
  /// one item longer.
  [[nodiscard]] int share_begin(int count) const noexcept {
    const int base = count / size_, extra = count % size_;
    return rank_ * base + (rank_ < extra ? rank_ : extra);
  }
  [[nodiscard]] int share_end(int count) const noexcept {
    const int base = count / size_, extra = count % size_;
    return share_begin(count) + base + (rank_ < extra ? 1 : 0);
  }

  /// body(i) for i in this thread's share of [0, count). No barrier.
  template <typename Body>
  void for_each(int count, Body&& body) {
    const long long step = step_++;
    if (errors_->failed.load(std::memory_order_relaxed)) return;
    const int end = share_end(count);
    for (int i = share_begin(count); i < end; ++i) {
      try {
        body(i);
      } catch (...) {
        keep(step, i);
        return;
      }
    }
  }

  /// body(begin, end) once for this thread's share of [0, count), when it is not empty.
  template <typename Body>
  void for_share(int count, Body&& body) {
    const long long step = step_++;
    if (errors_->failed.load(std::memory_order_relaxed)) return;
    const int begin = share_begin(count), end = share_end(count);
    if (begin >= end) return;
    try {
      body(begin, end);
    } catch (...) {
      keep(step, begin);
    }
  }

  /// body(i) for the items of [0, count) this thread claims, one at a time, from `next` (the
  /// team's shared counter, 0 before the step): a dynamic share, for items that become ready at
  /// different times (the level-0 groups, behind the FPS that picks their centroids;
  /// src/network/network.cpp). Which thread runs an item then varies from run to run, so an
  /// item's result must depend on the item alone (per-thread scratch by rank, as everywhere).
  /// No barrier.
  template <typename Body>
  void for_each_claimed(std::atomic<int>& next, int count, Body&& body) {
    const long long step = step_++;
    for (;;) {
      if (errors_->failed.load(std::memory_order_relaxed)) return;
      const int i = next.fetch_add(1, std::memory_order_relaxed);
      if (i >= count) return;
      try {
        body(i);
      } catch (...) {
        keep(step, i);
        return;
      }
    }
  }
  /// Waits until `value` >= `target`, a value another thread of the team publishes with release
  /// stores (loaded here with acquire, so what was written before the store is visible). Returns
  /// false at once when a step of the team failed (the value may then never come): the caller
  /// skips its item. In a team of one nothing can publish while this waits, so there the value
  /// must be there already (std::logic_error otherwise).
  [[nodiscard]] bool wait_until(const std::atomic<int>& value, int target) const {
    for (int polls = 0; value.load(std::memory_order_acquire) < target; ++polls) {
      if (errors_->failed.load(std::memory_order_relaxed)) return false;
      if (size_ == 1)
        throw std::logic_error("dslo::kernels::Team::wait_until: a team of one waits");
      if (polls < kSpinPolls) {
        cpu_relax();
      } else {
        std::this_thread::yield();  // the publisher may share this core (a busy machine)
      }
    }
    return true;
  }
  /// body() on the thread of rank `rank % size()` only. No barrier.
  template <typename Body>
  void single(int rank, Body&& body) {
    for_each(size_, [&](int i) {
      if (i == rank % size_) body();
    });
  }

  /// Waits for every thread of the team (nothing for a team of one).
  void barrier() const {
    if (size_ > 1) {
#pragma omp barrier
    }
  }

 private:
  static constexpr int kSpinPolls = 256;
  static void cpu_relax() noexcept {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
  }
  void keep(long long step, int item) {
    const long long key = step * (1LL << 31) + item;
#pragma omp critical(dslo_team_error)
    if (!errors_->error || key < errors_->first) {
      errors_->first = key;
      errors_->error = std::current_exception();
    }
    errors_->failed.store(true, std::memory_order_relaxed);
  }

  TeamErrors* errors_;
  int rank_, size_;
  long long step_ = 0;
};

template <typename Body>
void parallel_region(int num_threads, Body&& body) {
  const int threads = resolve_threads(num_threads);
  TeamErrors errors;
  if (threads <= 1) {
    Team team(errors, 0, 1);
    body(team);
  } else {
#pragma omp parallel num_threads(threads)
    {
      Team team(errors, omp_get_thread_num(), omp_get_num_threads());
      body(team);
    }
  }
  if (errors.error) std::rethrow_exception(errors.error);
}

/// body(i, thread) for i in [0, count): one region of one step (on the calling thread for one
/// thread or one item).
template <typename Body>
void parallel_for(int count, int num_threads, Body&& body) {
  parallel_region(count > 1 ? num_threads : 1,
                  [&](Team& team) { team.for_each(count, [&](int i) { body(i, team.rank()); }); });
}

}  // namespace dslo::kernels
