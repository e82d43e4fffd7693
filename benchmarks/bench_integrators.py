"""Error-controlled integrators (and step limits) on the paper scenarios.

For each scenario and each integrator (at ``--accuracy``, default 1e-4) and
each ``--max-steps`` value, one run in a subprocess (killed after
``--timeout`` seconds: the explicit integrators on task_abort's stiff abort
need tens of thousands of steps) prints the steps, derivative evaluations,
wall time and the largest relative difference of the metrics of
bench_closed_loop (peak contact force, final position and orientation
errors, largest peak residual) from a reference run of the scenario as it
is, at 100x tighter accuracy. Also measured: the supervisor's period and
the logging period, which put a step boundary every millisecond.

    python benchmarks/bench_integrators.py
    python benchmarks/bench_integrators.py --scenarios task_abort \\
        --integrators radau3 implicit_euler --set robot.reflected_inertia=[...]
"""

import argparse
import json
import subprocess
import sys

from bench_closed_loop import METRICS, PAPER_SCENARIOS, _metrics

from lwr_safety import load_scenario, simulate
from lwr_safety.scenario import apply_overrides

INTEGRATORS = (
    "runge_kutta3",
    "bogacki_shampine3",
    "runge_kutta5",
    "radau1",
    "radau3",
    "implicit_euler",
)


def run_one(name: str, overrides: list[str]) -> dict:
    """One run; its stats and metrics."""
    scenario = apply_overrides(load_scenario(name), overrides)
    result = simulate(scenario)
    return {"stats": result.stats, "metrics": _metrics(result)}


def in_subprocess(name, overrides, timeout):
    command = [sys.executable, __file__, "--one", name, *overrides]
    try:
        done = subprocess.run(
            command, capture_output=True, text=True, timeout=timeout, check=True
        )
    except subprocess.TimeoutExpired:
        return None
    except subprocess.CalledProcessError as error:
        return {"error": error.stderr.strip().splitlines()[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def worst_difference(metrics: dict, reference: dict) -> float:
    return max(
        abs(metrics[key] - reference[key]) / abs(reference[key]) for key in METRICS
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--one", nargs="+", help=argparse.SUPPRESS)
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS))
    parser.add_argument("--integrators", nargs="+", default=list(INTEGRATORS))
    parser.add_argument("--accuracy", type=float, default=1e-4)
    parser.add_argument("--max-steps", nargs="+", type=float, default=[1e-3])
    parser.add_argument(
        "--set", nargs="*", default=[], help="extra overrides for every run"
    )
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--reference-timeout", type=float, default=300.0)
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(run_one(args.one[0], args.one[1:])))
        return

    for name in args.scenarios:
        base = load_scenario(name)
        reference = in_subprocess(
            name,
            [*args.set, f"simulator.accuracy={base.simulator.accuracy / 100}"],
            args.reference_timeout,
        )
        print(f"\n== {name} (its own integrator: {base.simulator.integrator})")
        if reference is None or "error" in reference:
            print(f"  reference: {reference or 'timed out'}")
            continue
        print(
            f"  reference at accuracy {base.simulator.accuracy / 100:g}: "
            f"{reference['stats']['steps']} steps, "
            f"{reference['stats']['wall_time']:.1f} s"
        )
        print(
            f"  {'integrator':18s} {'max_step':>8s} {'steps':>7s} {'derivs':>7s} "
            f"{'wall s':>7s} {'RTF':>6s} {'worst metric diff':>18s}"
        )
        for integrator in args.integrators:
            for max_step in args.max_steps:
                overrides = [
                    *args.set,
                    f"simulator.integrator={integrator}",
                    f"simulator.accuracy={args.accuracy}",
                    f"simulator.max_step={max_step}",
                ]
                run = in_subprocess(name, overrides, args.timeout)
                prefix = f"  {integrator:18s} {max_step:8.0e}"
                if run is None:
                    print(f"{prefix}  > {args.timeout:.0f} s (stopped)")
                    continue
                if "error" in run:
                    print(f"{prefix}  error: {run['error']}")
                    continue
                stats = run["stats"]
                diff = worst_difference(run["metrics"], reference["metrics"])
                print(
                    f"{prefix} {stats['steps']:7d} "
                    f"{stats['derivative_evaluations']:7d} "
                    f"{stats['wall_time']:7.2f} {stats['real_time_factor']:6.3f} "
                    f"{100 * diff:17.3f}%"
                )


if __name__ == "__main__":
    main()
