#!/usr/bin/env python3
"""Two or more builds' dslo_bench, alternated round by round: the honest comparison on a machine
whose speed changes from minute to minute (bench/PROFILE.md sections 1 and 15).

    python3 bench/compare_builds.py [--rounds 8] [--frames 20] [--threads 1,2] \\
        [--weights FILE] [--points N] NAME=BUILD_DIR NAME=BUILD_DIR ...

Each round runs `BUILD_DIR/bench/dslo_bench --json` of every build in turn (full schedule, the same
synthetic scans, weights, threads and frames). Printed per thread count and build: the frame's and
every stage's p50, as the median and the minimum over the rounds (the minimum is the least
disturbed run: contention only slows a run down), and the median over rounds of the per-round
ratio to the first build, which cancels the machine's drift between rounds. The 1-minute load
average before each run is printed too. Standard library only.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

STAGES = ["preprocess", "pyramid", "coarse", "level3", "level2", "level1", "level0"]


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("builds", nargs="+", metavar="NAME=BUILD_DIR")
    p.add_argument("--rounds", type=int, default=8)
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--warmup", type=int, default=3)
    p.add_argument("--threads", default="1,2")
    p.add_argument("--points", type=int, default=0, help="input size N (default: the model's)")
    here = os.path.dirname(os.path.abspath(__file__))
    p.add_argument("--weights",
                   default=os.path.join(here, "..", "tests", "data", "golden_full_weights.safetensors"))
    args = p.parse_args(argv)
    builds = []
    for spec in args.builds:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            p.error(f"{spec!r}: expected NAME=BUILD_DIR")
        binary = os.path.join(path, "bench", "dslo_bench")
        if not os.access(binary, os.X_OK):
            p.error(f"{spec!r}: no executable {binary}")
        builds.append((name, binary))
    if len({n for n, _ in builds}) != len(builds):
        p.error("build names must differ")
    if args.rounds < 1 or args.frames < 1:
        p.error("--rounds and --frames must be >= 1")
    return args, builds


def run_once(binary, args):
    cmd = [binary, "--weights", args.weights, "--frames", str(args.frames), "--warmup",
           str(args.warmup), "--threads", args.threads, "--schedules", "full", "--no-gemm", "--json"]
    if args.points:
        cmd += ["--points", str(args.points)]
    env = dict(os.environ)
    env.setdefault("OMP_WAIT_POLICY", "passive")
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    result = {}
    for case in json.loads(out)["cases"]:
        row = {"total": case["latency_ms"]["p50"], "cpu": case["cpu_ms"]["p50"]}
        row.update({s: case["stages_ms"][s]["p50"] for s in STAGES if s in case["stages_ms"]})
        result[case["threads"]] = row
    return result


def load1():
    with open("/proc/loadavg") as f:
        return f.read().split()[0]


def main(argv=None):
    args, builds = parse_args(sys.argv[1:] if argv is None else argv)
    runs = {name: [] for name, _ in builds}  # name -> [ {threads: row} per round ]
    for r in range(1, args.rounds + 1):
        for name, binary in builds:
            load = load1()
            runs[name].append(run_once(binary, args))
            totals = "  ".join(f"{t}t {row['total']:.1f}" for t, row in sorted(runs[name][-1].items()))
            print(f"round {r} {name:<10} {totals} ms  (load {load} before)", flush=True)
    first = builds[0][0]
    columns = ["total"] + [s for s in STAGES if s != "coarse"] + ["cpu"]
    print(f"\np50 [ms] over {args.rounds} rounds: median / minimum; ratio = median of the per-round "
          f"ratios to {first}")
    for threads in sorted(runs[first][0]):
        print(f"\nthreads {threads}")
        print(f"  {'build':<10} " + " ".join(f"{c:>15}" for c in columns))
        for name, _ in builds:
            cells = []
            for c in columns:
                values = [run[threads].get(c, 0.0) for run in runs[name]]
                cells.append(f"{statistics.median(values):7.2f} /{min(values):6.2f}")
            print(f"  {name:<10} " + " ".join(f"{x:>15}" for x in cells))
            if name != first:
                ratios = []
                for c in columns:
                    per_round = [run[threads].get(c, 0.0) / base[threads][c]
                                 for run, base in zip(runs[name], runs[first])
                                 if base[threads].get(c, 0.0) > 0]
                    ratios.append(f"{statistics.median(per_round):15.3f}" if per_round else " " * 15)
                print(f"  {'  ratio':<10} " + " ".join(ratios))
    return 0


if __name__ == "__main__":
    sys.exit(main())
