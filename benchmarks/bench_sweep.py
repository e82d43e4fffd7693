"""Throughput of a sweep on Dask: runs per minute with 1 and 2 workers.

Runs the same sweep (``orientation_relaxation``, ``supervisor.r_relax`` over
eight values by default) one run after another in this process (the
baseline: plain ``simulate`` calls), then through
:func:`lwr_safety.engine.run_tasks` on

- a local cluster (``LocalCluster``, one single-threaded worker process each),
- an external cluster: a ``dask scheduler`` and ``dask worker`` processes
  (with :func:`lwr_safety.engine.worker_environment`)
  started here on 127.0.0.1, reached by its address as ``--scheduler`` does,

with 1 and 2 workers, the configurations alternating over ``--repeats``.
Each cluster is started, then warmed up (one task on every worker imports
the package and runs a 10 ms scenario, then a one-run study goes through
the engine) before the clock starts; that start-up is reported apart. The
table is written (``out``) as in a real study.

Per configuration it prints the runs per minute, the speed-up of 2 workers
over 1, and Dask's overhead per run: the time per run on one worker minus
the run's own time in its worker (``wall_time``: building the diagram and
simulating), as a share of that run time; and whether every configuration
gives the baseline's rows (all but the wall time and the worker).

    python benchmarks/bench_sweep.py
    python benchmarks/bench_sweep.py --repeats 2 --values 2.5 3 4 6
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from lwr_safety import apply_overrides, load_scenario, simulate
from lwr_safety.engine import (
    local_client,
    run_records,
    usable_cores,
    worker_environment,
)
from lwr_safety.study import ROW_KEYS, row_from_result, run_scenario

UNTIMED = [k for k in ROW_KEYS if k != "wall_time"]


def warm_up() -> None:
    """In a worker: the study's modules imported and one 10 ms run."""
    import lwr_safety.study  # noqa: F401  (what the tasks' function needs)

    simulate(
        apply_overrides(load_scenario("no_relaxation"), ["simulator.duration=0.01"])
    )


class ExternalCluster:
    """A ``dask scheduler`` and N ``dask worker`` processes on 127.0.0.1."""

    def __init__(self, workers: int, folder: Path):
        bin_dir = Path(sys.executable).parent
        file = folder / "scheduler.json"
        self.processes = [
            subprocess.Popen(
                [bin_dir / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0"]
                + ["--scheduler-file", file, "--dashboard-address", ":0"],
                stdout=subprocess.DEVNULL,
                stderr=(folder / "scheduler.log").open("w"),
            )
        ]
        while not file.exists():
            if self.processes[0].poll() is not None:
                raise RuntimeError((folder / "scheduler.log").read_text())
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        for i in range(workers):
            self.processes.append(
                subprocess.Popen(
                    [bin_dir / "dask", "worker", self.address, "--nthreads", "1"]
                    + ["--host", "127.0.0.1", "--no-dashboard"]
                    + ["--local-directory", folder],
                    env=os.environ | worker_environment(),
                    stdout=subprocess.DEVNULL,
                    stderr=(folder / f"worker{i}.log").open("w"),
                )
            )

    def close(self) -> None:
        for process in reversed(self.processes):
            process.terminate()
        for process in self.processes:
            process.wait(timeout=30)


def sweep_tasks(args):
    base = load_scenario(args.scenario)
    if args.duration is not None:
        base = apply_overrides(base, [f"simulator.duration={args.duration}"])
    return base, [
        {
            "scenario": apply_overrides(base, [f"{args.field}={v}"]),
            "field": args.field,
            "value": float(v),
        }
        for v in args.values
    ]


def sequential(tasks) -> tuple[float, list[dict]]:
    """The baseline: one run after another, here (after a warm-up run)."""
    warm_up()
    start = time.perf_counter()
    rows = [
        row_from_result(simulate(t["scenario"]), t["field"], t["value"]) for t in tasks
    ]
    return time.perf_counter() - start, rows


def on_dask(kind: str, workers: int, tasks, folder: Path) -> dict:
    """One configuration: start-up, the timed sweep, its rows."""
    from distributed import Client

    start = time.perf_counter()
    if kind == "local":
        client, cluster = local_client(workers), None
    else:
        cluster = ExternalCluster(workers, folder)
        client = Client(cluster.address, timeout=30)
    try:
        client.wait_for_workers(workers, timeout=300)
        # One warm-up task on each worker, in its task thread (a first task
        # there costs more than client.run's warm-up alone would show).
        client.gather(
            [
                client.submit(warm_up, workers=[address], pure=False)
                for address in client.scheduler_info(n_workers=-1)["workers"]
            ]
        )
        # And one small study through the engine: a client's first study
        # pays once for what its next ones reuse (about 1 s on an external
        # cluster).
        tiny = apply_overrides(tasks[0]["scenario"], ["simulator.duration=0.01"])
        run_records(
            run_scenario,
            [{**tasks[0], "scenario": tiny}],
            client=client,
            progress=False,
        )
        startup = time.perf_counter() - start
        start = time.perf_counter()
        rows = run_records(
            run_scenario,
            tasks,
            client=client,
            out=folder / "out",
            name="sweep",
            progress=False,
        )
        elapsed = time.perf_counter() - start
    finally:
        client.close()
        if cluster is None:
            client.cluster.close()
        else:
            cluster.close()
    return {"startup": startup, "elapsed": elapsed, "rows": rows}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="orientation_relaxation")
    parser.add_argument("--field", default="supervisor.r_relax")
    parser.add_argument(
        "--values", nargs="+", default=["2.5", "3", "4", "5", "6", "7", "8", "9"]
    )
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--kinds", nargs="+", default=["local", "external"])
    args = parser.parse_args()
    base, tasks = sweep_tasks(args)
    n = len(tasks)
    configs = [(kind, w) for kind in args.kinds for w in (1, 2)]
    results = {c: [] for c in configs}
    baseline = []
    same = True
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            wall, reference = sequential(tasks)
            baseline.append(wall)
            for kind, w in configs:
                folder = Path(tmp) / f"{kind}{w}-{r}"
                folder.mkdir()
                result = on_dask(kind, w, tasks, folder)
                results[(kind, w)].append(result)
                same &= all(
                    a[k] == b[k]
                    for a, b in zip(result["rows"], reference, strict=True)
                    for k in UNTIMED
                ) and not any(row["error"] for row in result["rows"])
    load = os.getloadavg()
    print(
        f"sweep of {args.scenario} {args.field} over {n} values "
        f"({base.simulator.duration:g} s simulated each); {usable_cores()} usable "
        f"cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end; "
        f"best of {args.repeats}"
    )
    seq = min(baseline)
    rate = 60 * n / seq
    print(f"  in this process, one after another: {seq:6.2f} s, {rate:6.1f} runs/min")
    for kind in args.kinds:
        best = {w: min(results[(kind, w)], key=lambda x: x["elapsed"]) for w in (1, 2)}
        for w in (1, 2):
            b = best[w]
            run_time = statistics.mean(row["wall_time"] for row in b["rows"])
            plural = "s" if w > 1 else " "
            line = (
                f"  {kind:8s} {w} worker{plural}: {b['elapsed']:6.2f} s, "
                f"{60 * n / b['elapsed']:6.1f} runs/min (start-up "
                f"{b['startup']:.1f} s; a run's own time in its worker "
                f"{run_time:.3f} s)"
            )
            if w == 1:
                overhead = b["elapsed"] / n - run_time
                line += (
                    f"; Dask's overhead per run {1e3 * overhead:.1f} ms = "
                    f"{100 * overhead / run_time:.1f} % of a run; against one after "
                    f"another here: {100 * (b['elapsed'] / seq - 1):+.1f} %"
                )
            print(line)
        speedup = best[1]["elapsed"] / best[2]["elapsed"]
        print(f"  {kind:8s} speed-up, 2 workers / 1: {speedup:.2f}")
    print(f"  same rows as one after another (all but wall time, worker): {same}")


if __name__ == "__main__":
    main()
