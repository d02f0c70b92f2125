#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/) with clang, AddressSanitizer and UndefinedBehaviorSanitizer,
# and runs each for a while on the committed corpus. Findings (a crash, a sanitizer report, a
# broken promise of the target, a timeout, running out of memory) stop that target, are saved
# under BUILD_DIR/crashes/TARGET/ and make the script exit 1;
# keep each one as fuzz/regressions/TARGET/NAME (the normal test build replays them).
#   scripts/fuzz.sh [--seconds S] [--target weights|stream|all] [--build-dir DIR] [--jobs N]
#                   [--nice]
# Defaults: 60 s a target, both targets, build-fuzz/, one job. The working corpus grows in
# BUILD_DIR/corpus/TARGET/ and is kept between runs. Needs clang (scripts/install_deps.sh).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds=60 target=all build="$root/build-fuzz" jobs=1 nice=""
while (($#)); do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --target) target=$2; shift 2 ;;
    --build-dir) build=$2; shift 2 ;;
    --jobs) jobs=$2; shift 2 ;;
    --nice) nice="nice -n 19"; shift ;;
    -h|--help) sed -n 2,10p "${BASH_SOURCE[0]}"; exit 0 ;;
    *) echo "fuzz.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
cxx=$(command -v clang++ || command -v clang++-14 || true)
cc=$(command -v clang || command -v clang-14 || true)
if [[ -z "$cxx" || -z "$cc" ]]; then
  echo "fuzz.sh: clang is not installed (bash scripts/install_deps.sh installs it)" >&2
  exit 1
fi
targets=(weights stream)
[[ "$target" == all ]] || targets=("$target")

flags="-fsanitize=address,undefined,fuzzer-no-link -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_C_COMPILER="$cc" \
  -DCMAKE_CXX_COMPILER="$cxx" -DCMAKE_CXX_FLAGS="$flags" -DDSLO_BUILD_FUZZERS=ON \
  -DDSLO_BUILD_BENCH=OFF -DDSLO_WITH_PCL=OFF >/dev/null
$nice cmake --build "$build" --target "${targets[@]/#/fuzz_}" -- -j "$(nproc)"

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
for t in "${targets[@]}"; do
  work="$build/corpus/$t" crashes="$build/crashes/$t"
  mkdir -p "$work" "$crashes"
  # The weights target also starts from a complete valid file (4 MB, so not in fuzz/corpus).
  [[ "$t" == weights ]] && cp -n "$root/tests/data/golden_small_weights.safetensors" "$work/"
  parallel=()
  ((jobs > 1)) && parallel=(-jobs="$jobs" -workers="$jobs")
  echo "[fuzz] $t: $seconds s, corpus $work"
  $nice "$build/fuzz/fuzz_$t" -max_total_time="$seconds" -print_final_stats=1 -timeout=60 -report_slow_units=30 \
    -rss_limit_mb=4096 "${parallel[@]}" -artifact_prefix="$crashes/" "$work" "$root/fuzz/corpus/$t" \
    >"$build/fuzz_$t.log" 2>&1 || true
  grep -E "^(#[0-9]+ +DONE|stat::number_of_executed_units|stat::peak_rss|==[0-9]+==ERROR|SUMMARY|fuzz_)" \
    "$build/fuzz_$t.log" || true
  # A crash, a leak, a timeout (-timeout, 60 s) or running out of memory is a finding; an input
  # over -report_slow_units (30 s of wall time) is listed, to be timed again on a quiet machine
  # (on a loaded one, or under nice, wall time says little).
  if ls "$crashes"/crash-* "$crashes"/leak-* "$crashes"/timeout-* "$crashes"/oom-* >/dev/null 2>&1; then
    echo "[fuzz] $t: findings in $crashes" >&2
    status=1
  fi
  if ls "$crashes"/slow-unit-* >/dev/null 2>&1; then
    echo "[fuzz] $t: slow inputs (wall time) in $crashes" >&2
  fi
done
exit $status
