"""Throughput of a sweep: one run at a time vs ``jobs`` runs at a time.

Runs the same sweep (``orientation_relaxation``, ``supervisor.r_relax`` over
four values by default) sequentially and with ``--jobs`` worker processes,
alternately, and prints the wall time of each and their ratio, and checks
that both give the same rows (all but the wall times).

    python benchmarks/bench_sweep.py --jobs 2
"""

import argparse
import os
import time

from lwr_safety import apply_overrides, load_scenario
from lwr_safety.study import ROW_KEYS, sweep


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="orientation_relaxation")
    parser.add_argument("--field", default="supervisor.r_relax")
    parser.add_argument("--values", nargs="+", default=["2.5", "3", "4", "6"])
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--jobs", type=int, default=os.cpu_count())
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        scenario = apply_overrides(scenario, [f"simulator.duration={args.duration}"])
    walls = {1: [], args.jobs: []}
    rows = {}
    for _ in range(args.repeats):
        for jobs in walls:
            start = time.perf_counter()
            rows[jobs] = sweep(scenario, args.field, args.values, jobs=jobs)
            walls[jobs].append(time.perf_counter() - start)
    untimed = [k for k in ROW_KEYS if k != "wall_time"]
    same = all(
        a[k] == b[k]
        for a, b in zip(rows[1], rows[args.jobs], strict=True)
        for k in untimed
    )
    one, many = min(walls[1]), min(walls[args.jobs])
    print(
        f"sweep of {args.scenario} {args.field} over {len(args.values)} values "
        f"({scenario.simulator.duration:g} s each), nproc {os.cpu_count()}, "
        f"best of {args.repeats}:"
    )
    print(f"  jobs=1          {one:7.2f} s")
    print(f"  jobs={args.jobs:<10d} {many:7.2f} s   speed-up {one / many:.2f}")
    print(f"  same rows: {same}")


if __name__ == "__main__":
    main()
