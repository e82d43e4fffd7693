"""Speed of the closed loop on the paper scenarios, and what it costs.

Prints, for each paper scenario, measured in one run on this machine:

1. wall time of ``Simulator.AdvanceTo`` (``SimulationResult.stats``) and the
   real-time factor (simulated s per wall s), the median of ``--repeats``
   runs after one warm-up run, with the integrator's statistics;
2. the Python overhead: that wall time divided by the wall time of the plant
   alone (arm + sphere, the same integrator, accuracy and max step, one C++
   state logger at the logging period) replaying the logged actuation through
   a TrajectorySource (first-order hold), also a median;
3. the cost of one evaluation of each LeafSystem, as a ratio to one
   ``CalcMassMatrix`` of the arm plant (each includes setting a fresh input
   state, so that no cache entry is reused): the observer's time
   derivatives, the controller's ``actuation`` output in each mode, the
   supervisor's periodic update as run by a Simulator, the contact monitor's
   output at a state in contact;
4. the accuracy: the metrics (peak contact force, final position and
   orientation errors, largest peak residual) against a reference run of the
   same scenario at 100x tighter integrator accuracy (``--reference-factor``;
   ``--no-reference`` to skip; ``--reference-integrator runge_kutta3`` for
   task_abort, whose radau3 reference at 1e-6 did not finish within 15
   minutes on the 2-core machine).

With ``--backends compiled drake`` (the default) the closed loop runs on
each backend of the observer and the controller (``simulator.backend``),
the runs alternating so that both see the same load, and the summary gives
their ratio; the leaf costs are measured on each backend too.

With ``--sampled PERIOD`` it instead compares, per scenario, the continuous
loop with the controller and the observer sampled at PERIOD (a zero-order
hold and the discrete residual, ``controller.period`` and
``observer.period``): the real-time factors (the variants alternating) and
every paper metric of both.

With ``--estimator`` it instead compares, per scenario, the CPU time of
the loop's ``Simulator.AdvanceTo`` with and without the contact estimator
(``estimator.enabled``), the variants alternating run by run, with the
estimator's updates counted and timed.

The machine is shared and noisy: compare figures from the same run.

    python benchmarks/bench_closed_loop.py
    python benchmarks/bench_closed_loop.py --repeats 3 \\
        --scenarios no_relaxation --no-reference
    python benchmarks/bench_closed_loop.py --repeats 3 --no-reference \\
        --set "robot.reflected_inertia=[3.18, 3.28, 2.01, 1.92, 0.776, 0.391, 0.399]"
    python benchmarks/bench_closed_loop.py --sampled 1e-3 --repeats 3 \\
        --set simulator.integrator=runge_kutta3
    python benchmarks/bench_closed_loop.py --estimator --repeats 5
"""

import argparse
import importlib.metadata
import os
import statistics
import time
import timeit

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from lwr_safety import load_scenario, simulate
from lwr_safety.diagram import build_diagram
from lwr_safety.modes import Mode
from lwr_safety.plant import add_scene_plant
from lwr_safety.scenario import apply_overrides
from lwr_safety.simulation import set_initial_state
from lwr_safety.systems.collision_supervisor import CollisionSupervisor

PAPER_SCENARIOS = ("no_relaxation", "orientation_relaxation", "task_abort")

METRICS = (
    "peak_contact_force",
    "final_position_error",
    "final_orientation_error_rpy_norm_deg",
    "peak_residual_max",
)


def _metrics(result) -> dict:
    m = result.metrics
    return {
        "peak_contact_force": m["peak_contact_force"],
        "final_position_error": m["final_position_error"],
        "final_orientation_error_rpy_norm_deg": m[
            "final_orientation_error_rpy_norm_deg"
        ],
        "peak_residual_max": float(np.max(m["peak_residual"])),
    }


def closed_loop(scenario, repeats: int, backends=("compiled",)):
    """Median wall time of ``repeats`` runs after a warm-up, per backend.

    The backends alternate, run by run. Returns {backend: (median wall time,
    the last result)}.
    """
    variants = {
        b: apply_overrides(scenario, [f"simulator.backend={b}"]) for b in backends
    }
    results = {b: simulate(variant) for b, variant in variants.items()}  # warm-up
    walls = {b: [] for b in backends}
    for _ in range(repeats):
        for b, variant in variants.items():
            results[b] = simulate(variant)
            walls[b].append(results[b].stats["wall_time"])
    return {b: (statistics.median(walls[b]), results[b]) for b in backends}


SAMPLED_METRICS = (
    "peak_contact_force",
    "contact_speed_at_peak_impact",
    "max_contact_speed",
    "num_impacts",
    "links_hit",
    "modes_visited",
    "first_detection_time",
    "max_detection_delay",
    "peak_position_error",
    "final_position_error",
    "peak_orientation_error_rpy_norm_deg",
    "final_orientation_error_rpy_norm_deg",
    "abort_time",
    "rest_time",
)


def sampled_comparison(scenarios, overrides, period: float, repeats: int) -> None:
    """Continuous loop vs the controller and the observer sampled at ``period``.

    Per scenario, the two variants alternate run by run (median wall time of
    ``repeats`` runs after a warm-up of each); then every paper metric of
    the sampled loop beside the continuous one.
    """
    sampled_overrides = [f"controller.period={period}", f"observer.period={period}"]
    rows = []
    for name in scenarios:
        scenario = apply_overrides(load_scenario(name), overrides)
        variants = {
            "continuous": scenario,
            "sampled": apply_overrides(scenario, sampled_overrides),
        }
        results = {k: simulate(v) for k, v in variants.items()}  # warm-up
        walls = {k: [] for k in variants}
        for _ in range(repeats):
            for k, variant in variants.items():
                results[k] = simulate(variant)
                walls[k].append(results[k].stats["wall_time"])
        duration = scenario.simulator.duration
        print(f"\n== {name}: {scenario.simulator.integrator}, {duration:g} s simulated")
        for k in variants:
            wall = statistics.median(walls[k])
            print(
                f"  {k:10s} {wall:.3f} s wall (median of {repeats}), RTF "
                f"{duration / wall:.2f}; {_format_stats(results[k].stats)}"
            )
        c, s = results["continuous"].metrics, results["sampled"].metrics
        print(f"  {'metric':30s} {'continuous':>14s} {'sampled':>14s}  change")
        for key in SAMPLED_METRICS:
            a, b = c[key], s[key]
            if isinstance(a, float) and isinstance(b, float):
                change = f"{b - a:+.4g} ({100 * (b - a) / abs(a):+.2f} %)" if a else ""
                print(f"  {key:30s} {a:14.6g} {b:14.6g}  {change}")
            else:
                print(f"  {key:30s} {a!s:>14s} {b!s:>14s}  {'same' if a == b else ''}")
        a = float(np.max(c["peak_residual"]))
        b = float(np.max(s["peak_residual"]))
        print(
            f"  {'peak_residual_max':30s} {a:14.6g} {b:14.6g}  "
            f"{b - a:+.4g} ({100 * (b - a) / a:+.2f} %)"
        )
        rows.append((name, *(duration / statistics.median(walls[k]) for k in variants)))
    print("\n== summary: real-time factors")
    for name, rtf_c, rtf_s in rows:
        print(
            f"  {name:24s} continuous {rtf_c:.2f}, sampled {rtf_s:.2f} "
            f"({rtf_s / rtf_c:.2f}x)"
        )


def estimator_comparison(scenarios, overrides, repeats: int) -> None:
    """The loop with the contact estimator against the loop without it.

    Per scenario, the two variants alternate run by run, after a warm-up of
    each; the figure is the CPU time (``time.process_time``, which another
    process on the machine inflates less than wall time) of
    ``Simulator.AdvanceTo``, median of ``repeats`` runs. The estimator's
    periodic updates are counted and their CPU time summed in the runs with
    it (median total).
    """
    from lwr_safety.systems.contact_estimator import ContactEstimator

    timing = {"updates": 0, "active": 0, "seconds": 0.0, "advance": 0.0}
    update = ContactEstimator._update
    lowest = ContactEstimator._lowest
    advance = Simulator.AdvanceTo

    def timed_update(self, context, discrete_state):
        start = time.process_time()
        update(self, context, discrete_state)
        timing["seconds"] += time.process_time() - start
        timing["updates"] += 1

    def counted_lowest(self, detect):
        k = lowest(self, detect)
        timing["active"] += k > 0
        return k

    def timed_advance(simulator, boundary_time):
        start = time.process_time()
        out = advance(simulator, boundary_time)
        timing["advance"] += time.process_time() - start
        return out

    ContactEstimator._update = timed_update
    ContactEstimator._lowest = counted_lowest
    Simulator.AdvanceTo = timed_advance
    rows = []
    try:
        for name in scenarios:
            scenario = apply_overrides(load_scenario(name), overrides)
            variants = {
                "with": apply_overrides(scenario, ["estimator.enabled=true"]),
                "without": apply_overrides(scenario, ["estimator.enabled=false"]),
            }
            for variant in variants.values():
                simulate(variant)  # warm-up
            cpu = {k: [] for k in variants}
            spent, counts = [], None
            for _ in range(repeats):
                for k, variant in variants.items():
                    timing.update(updates=0, active=0, seconds=0.0, advance=0.0)
                    simulate(variant)
                    cpu[k].append(timing["advance"])
                    if k == "with":
                        spent.append(timing["seconds"])
                        counts = (timing["updates"], timing["active"])
            median = {k: statistics.median(c) for k, c in cpu.items()}
            print(f"\n== {name}: {scenario.simulator.duration:g} s simulated")
            for k in variants:
                print(
                    f"  {k:8s} estimator: AdvanceTo {median[k]:.3f} s CPU "
                    f"(median of {repeats})"
                )
            print(
                f"  estimator updates: {counts[0]}, {counts[1]} with the residual "
                f"above threshold; {statistics.median(spent):.3f} s CPU in them "
                f"(median), {100 * statistics.median(spent) / median['without']:.1f} "
                "% of the run without the estimator"
            )
            rows.append((name, median["with"], median["without"]))
    finally:
        ContactEstimator._update = update
        ContactEstimator._lowest = lowest
        Simulator.AdvanceTo = advance
    print("\n== summary: AdvanceTo CPU time")
    for name, with_, without in rows:
        print(
            f"  {name:24s} with {with_:.3f} s, without {without:.3f} s "
            f"({100 * (with_ / without - 1):+.0f} %)"
        )


def plant_alone(scenario, result, repeats: int) -> dict:
    """Median wall time of the plant replaying the logged actuation."""
    time_log = result.logs["time"]
    tau = result.logs["tau"]
    sim_config = scenario.simulator
    walls = []
    for _ in range(repeats + 1):
        builder = DiagramBuilder()
        plant, _, arm = add_scene_plant(builder, scenario)
        source = builder.AddSystem(
            TrajectorySource(PiecewisePolynomial.FirstOrderHold(time_log, tau.T))
        )
        builder.Connect(source.get_output_port(), plant.get_actuation_input_port(arm))
        LogVectorOutput(
            plant.get_state_output_port(arm), builder, sim_config.logging_period
        )
        wall, integrator = run_from_start(builder.Build(), plant, arm, scenario)
        walls.append(wall)
    return {
        "wall": statistics.median(walls[1:]),
        "steps": integrator.get_num_steps_taken(),
        "derivative_evaluations": integrator.get_num_derivative_evaluations(),
    }


def run_from_start(diagram, plant, arm, scenario):
    """Runs ``diagram`` from the scenario's initial arm state, its integrator.

    Returns:
        The wall time of Initialize and AdvanceTo (s), and the integrator.
    """
    sim_config = scenario.simulator
    simulator = Simulator(diagram)
    plant_context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.SetPositions(plant_context, arm, scenario.robot.q0)
    plant.SetVelocities(plant_context, arm, scenario.robot.v0)
    ApplySimulatorConfig(sim_config.drake_config(), simulator)
    start = time.perf_counter()
    simulator.Initialize()
    simulator.AdvanceTo(sim_config.duration)
    return time.perf_counter() - start, simulator.get_integrator()


def best_time(function, number=200, repeat=7) -> float:
    """Best mean time of one call (s) over ``repeat`` runs of ``number`` calls."""
    function()
    return min(timeit.repeat(function, number=number, repeat=repeat)) / number


def _fixed_context(system, root_context):
    """A context of ``system`` alone, inputs fixed at their values in the loop."""
    context = system.CreateDefaultContext()
    sub = system.GetMyContextFromRoot(root_context)
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        port.FixValue(context, port.EvalAbstract(sub).Clone())
    if context.num_continuous_states():
        context.SetContinuousState(sub.get_continuous_state_vector().CopyToVector())
    return context


def leaf_costs(
    scenario_name: str = "no_relaxation", t_contact=None, overrides=()
) -> dict:
    """Cost of one evaluation of each LeafSystem / one CalcMassMatrix (s)."""
    scenario = apply_overrides(load_scenario(scenario_name), list(overrides))
    diagram, parts = build_diagram(scenario)
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    set_initial_state(diagram, parts, root, scenario)
    sim_config = scenario.simulator
    ApplySimulatorConfig(sim_config.drake_config(), simulator)
    simulator.Initialize()
    simulator.AdvanceTo(t_contact)

    n = parts.arm_plant.num_velocities()
    x = parts.plant.get_state_output_port(parts.arm_instance).Eval(
        parts.plant.GetMyContextFromRoot(root)
    )
    states = [x.copy(), x + 1e-9]
    costs = {}

    # CalcMassMatrix with a fresh state each call.
    arm = parts.arm_plant
    arm_context = arm.CreateDefaultContext()
    k = [0]

    def mass_matrix():
        k[0] ^= 1
        arm.SetPositionsAndVelocities(arm_context, states[k[0]])
        arm.CalcMassMatrix(arm_context)

    costs["CalcMassMatrix"] = best_time(mass_matrix)

    def with_state(context, port, evaluate):
        def call():
            k[0] ^= 1
            port.FixValue(context, states[k[0]])
            evaluate()

        return best_time(call)

    observer = parts.observer
    obs_context = _fixed_context(observer, root)
    costs["observer derivatives"] = with_state(
        obs_context,
        observer.get_state_input_port(),
        lambda: observer.EvalTimeDerivatives(obs_context),
    )
    controller = parts.controller
    ctrl_context = _fixed_context(controller, root)
    actuation = controller.get_actuation_output_port()
    for mode in (Mode.NOMINAL, Mode.REACTING, Mode.RELAXED, Mode.ABORTED):
        controller.get_mode_input_port().FixValue(ctrl_context, [float(mode)])
        costs[f"controller actuation ({mode.name})"] = with_state(
            ctrl_context,
            controller.get_state_input_port(),
            lambda: actuation.Eval(ctrl_context),
        )
    monitor = parts.monitor
    mon_context = _fixed_context(monitor, root)
    contact = monitor.get_contact_force_output_port()
    costs["contact monitor (in contact)"] = with_state(
        mon_context,
        monitor.get_state_input_port(),
        lambda: contact.Eval(mon_context),
    )
    # The supervisor's periodic update as a Simulator runs it (event
    # dispatch and the state's copies included).
    supervisor = CollisionSupervisor(scenario.supervisor, num_joints=n)
    sup_sim = Simulator(supervisor)
    sup_context = sup_sim.get_mutable_context()
    r = parts.observer.get_residual_output_port().Eval(
        parts.observer.GetMyContextFromRoot(root)
    )
    supervisor.get_input_port(0).FixValue(sup_context, r)
    sup_sim.Initialize()
    period = scenario.supervisor.period
    updates = 2000
    start = time.perf_counter()
    sup_sim.AdvanceTo(updates * period)
    costs["supervisor update"] = (time.perf_counter() - start) / updates
    return costs


def _format_stats(stats: dict) -> str:
    return (
        f"steps {stats['steps']}, derivative evaluations "
        f"{stats['derivative_evaluations']}, error-control shrinkages "
        f"{stats['error_control_shrinkages']}, substep-failure shrinkages "
        f"{stats['substep_failure_shrinkages']}, largest step "
        f"{stats['largest_step']:.3g} s"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenarios", nargs="+", default=list(PAPER_SCENARIOS))
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="FIELD=VALUE",
        help="scenario overrides for every run, e.g. simulator.integrator=radau3",
    )
    parser.add_argument("--no-reference", action="store_true")
    parser.add_argument(
        "--reference-factor",
        type=float,
        default=100.0,
        help="the reference runs at accuracy / this factor",
    )
    parser.add_argument(
        "--reference-integrator",
        default=None,
        help="the reference's integrator (default: the scenario's); e.g. "
        "runge_kutta3 for task_abort, whose radau3 at 1e-6 does not finish",
    )
    parser.add_argument("--no-leaf-costs", action="store_true")
    parser.add_argument(
        "--backends",
        nargs="+",
        default=["compiled", "drake"],
        choices=["compiled", "drake"],
        help="the observer's and the controller's backends to compare",
    )
    parser.add_argument(
        "--sampled",
        type=float,
        default=None,
        metavar="PERIOD",
        help="instead: the continuous loop against the controller and the "
        "observer sampled at PERIOD s (e.g. 1e-3), speed and every metric",
    )
    parser.add_argument(
        "--estimator",
        action="store_true",
        help="instead: the loop with the contact estimator against without it",
    )
    args = parser.parse_args(argv)

    print(
        f"lwr_safety closed-loop benchmark, {time.strftime('%Y-%m-%d %H:%M')}, "
        f"nproc {os.cpu_count()}, Drake {importlib.metadata.version('drake')}"
    )
    if args.set:
        print(f"overrides: {' '.join(args.set)}")
    if args.sampled is not None:
        sampled_comparison(args.scenarios, args.set, args.sampled, args.repeats)
        return
    if args.estimator:
        estimator_comparison(args.scenarios, args.set, args.repeats)
        return
    rows = []
    for name in args.scenarios:
        scenario = apply_overrides(load_scenario(name), args.set)
        sim_config = scenario.simulator
        runs = closed_loop(scenario, args.repeats, args.backends)
        print(
            f"\n== {name}: {sim_config.integrator}, accuracy {sim_config.accuracy:g}, "
            f"max_step {sim_config.max_step:g} s, {sim_config.duration:g} s simulated"
        )
        for backend, (wall, result) in runs.items():
            print(
                f"  closed loop, {backend}: {wall:.3f} s wall (median of "
                f"{args.repeats}), real-time factor {sim_config.duration / wall:.3f}"
            )
            print(f"    {_format_stats(result.stats)}")
        wall, result = runs[args.backends[0]]
        alone = plant_alone(scenario, result, args.repeats)
        print(
            f"  plant alone replaying the torque: {alone['wall']:.3f} s wall, steps "
            f"{alone['steps']}, derivative evaluations "
            f"{alone['derivative_evaluations']}"
        )
        row = {"name": name, "alone": alone["wall"], "backends": {}}
        for backend, (wall, _) in runs.items():
            print(
                f"  Python overhead, {backend}: {wall / alone['wall']:.2f}x the "
                "plant alone"
            )
            row["backends"][backend] = {
                "wall": wall,
                "rtf": sim_config.duration / wall,
                "overhead": wall / alone["wall"],
            }
        if not args.no_reference:
            tight_overrides = [
                f"simulator.accuracy={sim_config.accuracy / args.reference_factor}"
            ]
            if args.reference_integrator:
                tight_overrides.append(
                    f"simulator.integrator={args.reference_integrator}"
                )
            tight = apply_overrides(scenario, tight_overrides)
            reference = simulate(tight)
            ours, ref = _metrics(result), _metrics(reference)
            print(
                f"  reference ({tight.simulator.integrator}) at accuracy "
                f"{tight.simulator.accuracy:g}: "
                f"{reference.stats['wall_time']:.1f} s wall, "
                f"{reference.stats['steps']} steps"
            )
            worst = 0.0
            for key in METRICS:
                diff = ours[key] - ref[key]
                rel = abs(diff) / abs(ref[key]) if ref[key] else float("inf")
                worst = max(worst, rel)
                print(
                    f"    {key:30s} {ours[key]:12.6g} vs {ref[key]:12.6g}  "
                    f"diff {diff:+.3g} ({100 * rel:.3f} %)"
                )
            row["worst_metric_rel"] = worst
        rows.append(row)

    if not args.no_leaf_costs:
        for backend in args.backends:
            costs = leaf_costs(
                t_contact=0.42, overrides=[*args.set, f"simulator.backend={backend}"]
            )
            base = costs["CalcMassMatrix"]
            print(
                f"\n== one evaluation of each LeafSystem, {backend} backend "
                "(no_relaxation, t = 0.42 s, in contact), fresh input state each call"
            )
            for key, value in costs.items():
                print(f"  {key:38s} {1e6 * value:8.1f} us  {value / base:7.1f}x M(q)")

    print("\n== summary")
    for row in rows:
        extra = (
            f", worst metric diff {100 * row['worst_metric_rel']:.3f} %"
            if "worst_metric_rel" in row
            else ""
        )
        parts = [
            f"{b} {v['wall']:.3f} s, RTF {v['rtf']:.2f}, overhead {v['overhead']:.1f}x"
            for b, v in row["backends"].items()
        ]
        walls = [v["wall"] for v in row["backends"].values()]
        ratio = f", {args.backends[-1]}/{args.backends[0]} {walls[-1] / walls[0]:.2f}"
        print(
            f"  {row['name']:24s} plant alone {row['alone']:.3f} s; "
            f"{'; '.join(parts)}{ratio if len(walls) > 1 else ''}{extra}"
        )


if __name__ == "__main__":
    main()
