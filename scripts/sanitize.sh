#!/usr/bin/env bash
# The C++ suite under the sanitizers (issue 10). One command:
#   bash scripts/sanitize.sh [asan|tsan|all]        (default: all; exit 1 on any failure)
#   asan  GCC with -fsanitize=address,undefined and no recovery (the first report fails its test),
#         LeakSanitizer on, into build-asan/: the whole ctest suite except fuzz.smoke (which makes
#         its own clang ASan+UBSan build, scripts/fuzz.sh) and the style checks (no code runs).
#   tsan  GCC with -fsanitize=thread into build-tsan/: the test of two dslo::Odometry streams in
#         two threads, one OpenMP thread a stream; the FPS publishing its picks to a reader thread.
# Why GCC's TSan with GCC's libgomp: libgomp is not built with TSan, so its barriers would show up
# as races; but a stream of 1 thread never enters an OpenMP region (kernels/parallel.hpp runs the
# body on the calling thread and the stream does not even ask OpenMP for its thread count), so
# the two-stream test runs only libdslo's code and std::thread, all instrumented. (Streams of
# several threads each would need an OpenMP runtime built for TSan: clang's libomp with its
# archer tool, which Debian does not package.)
set -uo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
what=${1:-all}
jobs=$(nproc)
failed=()

# Warnings stay errors, but for one: GCC 12 with -fsanitize reports its own AVX-512 intrinsics
# (the `__m256d __Y = __Y;` of _mm256_undefined_pd, inlined through Eigen) as used uninitialized.
configure() {  # DIR FLAGS
  cmake -S "$root" -B "$1" -G Ninja -DCMAKE_BUILD_TYPE=Release -DDSLO_WERROR=ON \
    -DCMAKE_CXX_FLAGS="$2 -fno-omit-frame-pointer -g -Wno-uninitialized -Wno-maybe-uninitialized" \
    -DDSLO_BUILD_BENCH=OFF >/dev/null
}

if [[ "$what" == asan || "$what" == all ]]; then
  build="$root/build-asan"
  echo "[sanitize] ASan + UBSan (GCC): building $build"
  if configure "$build" "-fsanitize=address,undefined -fno-sanitize-recover=all" &&
     cmake --build "$build" -j "$jobs"; then
    echo "[sanitize] ASan + UBSan: ctest"
    (cd "$build" &&
     ASAN_OPTIONS=detect_leaks=1:abort_on_error=1:detect_stack_use_after_return=1 \
     UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
     ctest --output-on-failure -j "$jobs" -E '^(fuzz\.smoke|style\.)') || failed+=("asan")
  else
    failed+=("asan (build)")
  fi
fi

if [[ "$what" == tsan || "$what" == all ]]; then
  build="$root/build-tsan"
  echo "[sanitize] TSan (GCC): building $build"
  if configure "$build" "-fsanitize=thread" &&
     cmake --build "$build" -j "$jobs" --target test_engine_stream dslo_kernel_tests; then
    echo "[sanitize] TSan: two streams in two threads, 1 OpenMP thread each"
    TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1 \
      "$build/tests/engine/test_engine_stream" "two streams in two threads give the results each gives alone" ||
      failed+=("tsan")
    # The FPS's published picks read by another std::thread while it picks (the protocol the
    # pyramid's level-0 groups rely on; kernels/fps.hpp), without OpenMP.
    echo "[sanitize] TSan: FPS picks published to a reader thread"
    TSAN_OPTIONS=halt_on_error=1 \
      "$build/tests/kernels/dslo_kernel_tests" "fps writes the picked points and publishes its picks as it goes" ||
      failed+=("tsan (fps)")
  else
    failed+=("tsan (build)")
  fi
fi

if ((${#failed[@]})); then
  echo "[sanitize] FAILED: ${failed[*]}" >&2
  exit 1
fi
echo "[sanitize] clean"
