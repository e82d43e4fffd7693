"""The ``lwr-safety`` command line.

::

    lwr-safety list
    lwr-safety simulate SCENARIO [--set FIELD=VALUE ...] [--out DIR] [--force]
                        [--meshcat] [--html FILE]
    lwr-safety reproduce [--out DIR] [--force] [--no-html] [--no-hydroelastic]
                         [--set FIELD=VALUE ...]
    lwr-safety sweep SCENARIO FIELD VALUE [VALUE ...] [--set FIELD=VALUE ...]
                     [--out DIR] [--force] [--jobs N | --scheduler ADDRESS]
                     [--save-results] [--quiet]
    lwr-safety compare [--base SCENARIO] [--set FIELD=VALUE ...] [--out DIR]
                       [--force] [--jobs N | --scheduler ADDRESS]
                       [--save-results] [--quiet]
    lwr-safety campaign isolation --runs N [--seed S] [--out DIR] [--workers W]
                        [--base SCENARIO] [--set FIELD=VALUE ...] [--force]
    lwr-safety campaign detection --runs N [--seed S] [--out DIR] [--force]
                       [--thresholds recommended|paper] [--model-error X]
                       [--payload KG] [--identified] [--collision-fraction F]
                       [--workers W]

SCENARIO is a shipped scenario's name (``lwr-safety list``) or a path to a
YAML file: text with a folder separator or ending in ``.yaml``/``.yml`` is a
path, any other text a shipped name (:func:`lwr_safety.scenario.load_scenario`).

Output folders are written atomically (:mod:`lwr_safety.output`): into a
temporary folder renamed at the end, refused while another run writes the
same folder, and never replacing an existing result unless ``--force`` is
given. An error in the input (unknown scenario, bad override, bad YAML, an
output folder that cannot be written or holds a result) is reported as one
line on stderr with exit status 2, before any simulation; a simulation that
fails reports one line with status 1 and saves what it computed, marked
partial (``--debug``, accepted before or after the command, shows the
traceback instead).

The study verbs (``sweep``, ``compare``) run on Dask distributed
(:mod:`lwr_safety.engine`) and write their table into ``--out`` as the runs
finish: a rerun of the same command resumes (``--force`` starts afresh); a
run that fails is recorded with its error, the others go on, and the exit
status is 1.
"""

import argparse
import os
import signal
import sys
import threading
import warnings
from pathlib import Path

from lwr_safety import simulation
from lwr_safety.formatting import format_metrics, format_transitions, format_value
from lwr_safety.output import check_writable_target, ensure_writable_dir, safe_name
from lwr_safety.scenario import (
    ScenarioError,
    apply_overrides,
    is_scenario_path,
    load_scenario,
    scenario_dir,
    scenario_names,
)

PROG = "lwr-safety"
EXIT_USAGE = 2
EXIT_FAILURE = 1


class UsageError(Exception):
    """A command line that cannot run as given (exit status 2)."""


def _load_named(text: str):
    """``load_scenario(text)``, saying which was taken if both exist.

    A local file or folder with a shipped scenario's name does not shadow it:
    the shipped one is taken, and a note on stderr says how to read the
    local one.
    """
    scenario = load_scenario(text)
    if not is_scenario_path(text):
        local = [p for p in (Path(text), Path(f"{text}.yaml")) if p.exists()]
        if local:
            print(
                f"lwr-safety: note: '{text}' is the shipped scenario; the local "
                f"'{local[0]}' is read when written as ./{local[0]}",
                file=sys.stderr,
            )
    return scenario


def _cmd_list(args) -> int:
    names = scenario_names()
    width = max(len(n) for n in names)
    for name in names:
        scenario = load_scenario(name)
        print(f"{name:<{width}}  {scenario.description}")
    print(f"(YAML files in {scenario_dir()})", file=sys.stderr)
    return 0


def _cmd_simulate(args) -> int:
    scenario = apply_overrides(_load_named(args.scenario), args.overrides)
    out = Path(args.out) if args.out else Path("results") / safe_name(scenario.name)
    html = Path(args.html) if args.html else None
    if html is not None and html.is_dir():
        raise ScenarioError(f"--html {html}: is a folder; give a file name")
    check_writable_target(out, force=args.force)
    if html is not None:
        ensure_writable_dir(html.parent if str(html.parent) else Path("."))
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
        print(f"Meshcat: {meshcat.web_url()}", file=sys.stderr, flush=True)
        if html is None:
            meshcat.StartRecording(frames_per_second=100.0)
    print(f"{scenario.name}: {scenario.description}", file=sys.stderr, flush=True)
    try:
        result = simulation.simulate(
            scenario, progress=not args.quiet, meshcat=meshcat, html_path=html
        )
    except simulation.SimulationFailedError as e:
        if args.debug or e.result is None:
            raise
        folder = e.result.save(out, force=args.force)
        _error(
            f"simulation failed {e} (partial result in {folder}; run with --debug "
            "for the traceback)"
        )
        return EXIT_FAILURE
    folder = result.save(out, force=args.force)
    print(f"scenario {scenario.name}: metrics")
    print(format_metrics(result.metrics))
    print("\n  supervisor transitions:")
    print(format_transitions(result.transitions))
    stats = result.stats
    print(
        f"\n  {stats['wall_time']:.2f} s wall, real-time factor "
        f"{format_value(stats.get('real_time_factor'))}, {stats['steps']} steps"
    )
    print(f"saved in {folder}")
    if html is not None:
        print(f"animation in {html}")
    if meshcat is not None:
        if html is None:
            meshcat.StopRecording()
            meshcat.PublishRecording()
        if sys.stdin.isatty():
            try:
                input(f"Meshcat at {meshcat.web_url()}: press Enter to quit. ")
            except (EOFError, KeyboardInterrupt):
                print()
    return 0


def _cmd_reproduce(args) -> int:
    from lwr_safety.reproduce import PAPER_SCENARIOS, reproduce

    names = args.only or list(PAPER_SCENARIOS)
    reproduce(
        args.out,
        names=names,
        overrides=args.overrides,
        html=not args.no_html,
        progress=not args.quiet,
        hydroelastic=not args.no_hydroelastic,
        force=args.force,
    )
    print(f"reproduced in {args.out}: see {Path(args.out) / 'comparison.md'}")
    return 0


def _study_options(args) -> dict:
    """The engine's options of a study verb; refuses --jobs with a scheduler."""
    from lwr_safety.engine import SCHEDULER_ENV

    scheduler = args.scheduler
    if scheduler is None and os.environ.get(SCHEDULER_ENV, "").strip():
        scheduler = os.environ[SCHEDULER_ENV]
    if scheduler is not None and args.jobs is not None:
        raise UsageError(
            f"--jobs sets the size of the local cluster; the cluster at "
            f"{scheduler} (--scheduler or {SCHEDULER_ENV}) runs the study on "
            "its own workers: give one or the other"
        )
    return {
        "progress": not args.quiet,
        "jobs": args.jobs,
        "scheduler": scheduler,
        "save_results": args.save_results,
        "force": args.force,
    }


def _finish_study(rows, scenario, out: Path, stem: str) -> int:
    """Prints the table, writes the figure and the scenario; 1 if a run failed."""
    from lwr_safety.output import atomic_write_text, write_figure
    from lwr_safety.scenario import scenario_to_yaml
    from lwr_safety.study import failed_rows, format_table, plot_sweep

    print(format_table(rows))
    atomic_write_text(out / "scenario.yaml", scenario_to_yaml(scenario))
    write_figure(plot_sweep(rows, "value"), out / f"{stem}.png")
    print(
        f"table in {out / f'{stem}.csv'} and {stem}.parquet, figure in "
        f"{out / f'{stem}.png'}, base scenario in {out / 'scenario.yaml'}"
    )
    failed = failed_rows(rows)
    if failed:
        first = failed[0]
        _error(
            f"{len(failed)} of {len(rows)} runs failed, the first "
            f"{first['overrides']}: {first['error']} (rerun the same command to "
            "run the failed ones again)"
        )
        return EXIT_FAILURE
    return 0


def _cmd_sweep(args) -> int:
    from lwr_safety.study import sweep, sweep_scenarios

    scenario = apply_overrides(_load_named(args.scenario), args.overrides)
    sweep_scenarios(scenario, args.field, args.values)  # validates every value
    default = Path("results") / safe_name(f"sweep_{scenario.name}_{args.field}")
    out = Path(args.out or default)
    options = _study_options(args)
    rows = sweep(scenario, args.field, args.values, out=out, **options)
    return _finish_study(rows, scenario, out, "sweep")


def _cmd_compare(args) -> int:
    from lwr_safety.study import compare_strategies, strategy_scenarios

    base = apply_overrides(_load_named(args.base), args.overrides)
    strategy_scenarios(base)  # validates every strategy on this base
    out = Path(args.out or "results/compare")
    options = _study_options(args)
    rows = compare_strategies(base, out=out, **options)
    return _finish_study(rows, base, out, "compare")


def _cmd_campaign_isolation(args) -> int:
    from lwr_safety.campaigns.isolation import TARGETS, run_campaign

    if args.real_robot is None and args.estimator_thresholds != "supervisor":
        raise UsageError("--estimator-thresholds: only with --real-robot")
    base = apply_overrides(load_scenario(args.base), args.overrides)
    # The study engine checks the folder, and resumes a campaign left in it.
    out = Path(args.out)
    _, summary = run_campaign(
        out,
        args.runs,
        args.seed,
        base=base,
        workers=args.workers,
        progress=not args.quiet,
        force=args.force,
        real_robot=False if args.real_robot is None else args.real_robot,
        estimator_thresholds=args.estimator_thresholds,
        # Under real-robot conditions, again after them: they set some of
        # the same fields.
        overrides=args.overrides if args.real_robot is not None else (),
    )
    print(
        f"{summary.get('impacts', 0)} impacts >= {summary['min_force']:g} N "
        f"over {summary['runs']} runs ({summary['failed_tasks']} failed tasks)"
    )
    for key, target in summary["targets"].items():
        verdict = {True: "met", False: "NOT met", None: "no data"}[target["met"]]
        value = target["value"]
        op, bound = TARGETS[key]
        print(f"  {key}: {format_value(value)} (target {op} {bound}) {verdict}")
    if summary.get("determined_missing"):
        print(
            f"  warning: {summary['determined_missing']} impacts come from rows "
            "kept from an older table, without 'determined' and scored by the "
            "estimator of then; --force runs them again"
        )
    determined = summary.get("determined", {})
    if determined.get("impacts"):
        figures = ", ".join(
            f"{key} {format_value(determined[key])}"
            for key in TARGETS
            if determined.get(key) is not None
        )
        print(
            f"  over the {determined['impacts']} impacts the contact torque "
            f"determines: {figures}"
        )
    print(f"table in {out / 'isolation.csv'}, summary in {out / 'summary.json'}")
    return 0


def _add_campaign_options(parser, runs_help: str, table: str, out: str) -> None:
    """The options every campaign takes: its size, seed, folder and workers."""
    parser.add_argument(
        "--runs", type=_count(1), required=True, metavar="N", help=runs_help
    )
    parser.add_argument(
        "--seed",
        type=_count(0),
        default=0,
        metavar="S",
        help="the campaign's seed: the same seed, the same runs (default 0)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default=out,
        help=f"where {table} go (default {out}); a campaign left there is resumed",
    )
    parser.add_argument(
        "--workers",
        type=_count(1),
        default=None,
        metavar="W",
        help="local worker processes (default one per core)",
    )
    _add_force_option(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_campaign_parsers(sub, common, override_help) -> None:
    """The ``campaign`` verb and its campaigns."""
    p_campaign = sub.add_parser(
        "campaign", help="seeded campaigns of many random runs", parents=common
    )
    campaigns = p_campaign.add_subparsers(
        dest="campaign", required=True, metavar="CAMPAIGN"
    )
    p_iso = campaigns.add_parser(
        "isolation",
        help="score the contact estimator's link, point and force at every impact",
        parents=common,
    )
    _add_campaign_options(
        p_iso,
        "runs (scenes)",
        "isolation.csv, summary.json and the figures",
        "results/campaign_isolation",
    )
    p_iso.add_argument(
        "--base",
        metavar="SCENARIO",
        default="no_relaxation",
        help="the scenario giving the loop and the sphere's contact "
        "(default no_relaxation)",
    )
    p_iso.add_argument(
        "--real-robot",
        nargs="?",
        const="all",
        default=None,
        metavar="CONDITIONS",
        help="run every scene under the detection campaign's real-robot "
        "conditions (1 kHz sampling, sensing noise, +-10%% model error, friction), "
        "seeded per run; CONDITIONS (default all) may name some of "
        "sampling,encoders,torque,model,friction (comma-separated)",
    )
    p_iso.add_argument(
        "--estimator-thresholds",
        choices=("supervisor", "fixed"),
        default="supervisor",
        help="with --real-robot: the estimator on the supervisor's (dynamic) "
        "thresholds at every update (default), or on the fixed r_low",
    )
    _add_set_option(p_iso, override_help)
    p_iso.set_defaults(func=_cmd_campaign_isolation)
    _add_detection_parser(campaigns, common)


def _cmd_campaign_detection(args) -> int:
    from lwr_safety.campaigns.detection import (
        PAPER,
        RECOMMENDED,
        RECOMMENDED_IDENTIFIED,
        detection_campaign,
        format_summary,
    )

    recommended = RECOMMENDED_IDENTIFIED if args.identified else RECOMMENDED
    conditions = {
        "model_error": args.model_error,
        "payload_mass": args.payload,
        "thresholds": PAPER if args.thresholds == "paper" else recommended,
        # Only when asked: a campaign without it keeps its task keys.
        **({"identified": True} if args.identified else {}),
    }
    summary = detection_campaign(
        args.runs,
        args.seed,
        args.out,
        collision_fraction=args.collision_fraction,
        conditions=conditions,
        overrides=args.overrides,
        force=args.force,
        progress=not args.quiet,
        workers=args.workers,
    )
    print(format_summary(summary))
    out = Path(args.out)
    print(f"rows in {out / 'campaign.csv'}, ROC in {out / 'roc.png'}")
    return 0


def _count(minimum: int):
    """An argparse type: a whole number >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(
                f"must be a whole number >= {minimum}, not {text!r}"
            )
        return value

    return parse


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, not {text!r}")
    return value


def _add_detection_parser(campaigns, common) -> None:
    """``lwr-safety campaign detection``: the seeded detection campaign."""
    p_det = campaigns.add_parser(
        "detection",
        help="false alarms, missed impacts and delays under real-robot conditions",
        parents=common,
    )
    _add_campaign_options(
        p_det,
        "number of runs, free motions and runs with a sphere alternating",
        "campaign.csv, summary.json and roc.png",
        "results/campaign_detection",
    )
    p_det.add_argument(
        "--collision-fraction",
        type=_fraction,
        default=0.5,
        metavar="F",
        help="the share of runs with a sphere, in [0, 1] (default 0.5)",
    )
    p_det.add_argument(
        "--thresholds",
        choices=("recommended", "paper"),
        default="recommended",
        help="the supervisor's thresholds (the paper's are always scored too)",
    )
    p_det.add_argument(
        "--model-error",
        type=_fraction,
        default=0.1,
        metavar="X",
        help="+-X on masses, inertias, reflected inertias and "
        "the friction model (default 0.1)",
    )
    p_det.add_argument(
        "--payload",
        type=_fraction,
        default=0.0,
        metavar="KG",
        help="an unknown payload of up to KG at the flange (default none)",
    )
    p_det.add_argument(
        "--identified",
        action="store_true",
        help="identify each robot's model from an excitation motion first and "
        "align the observer with the torque delay; the recommended thresholds "
        "are then those for an identified model",
    )
    _add_set_option(
        p_det,
        "override a scenario field in every run, after the real-robot "
        "conditions (repeatable), e.g. --set observer.K_I=[200,200,200,200,200,"
        "200,200]",
    )
    p_det.set_defaults(func=_cmd_campaign_detection)


def _jobs(text: str) -> int:
    """The type of ``--jobs`` for argparse: a whole number >= 1."""
    from lwr_safety.study import check_jobs

    try:
        return check_jobs(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be a whole number >= 1, not {text!r}"
        ) from None


def _add_study_options(parser: argparse.ArgumentParser) -> None:
    """The options of the study verbs: where the runs go, what is kept."""
    parser.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help="worker processes of the local Dask cluster (default: one per "
        "usable core; each run uses one)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the Dask cluster of this scheduler, tcp://HOST:PORT "
        "(default: $LWR_SAFETY_SCHEDULER, else a local cluster)",
    )
    parser.add_argument(
        "--save-results",
        action="store_true",
        help="save each run's result folder in OUT/<table>_runs/<key>",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="discard the runs already in the output folder and start afresh "
        "(without it a rerun skips the runs done)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no progress bar and no summary"
    )


def _add_set_option(parser: argparse.ArgumentParser, help_text: str) -> None:
    """The repeatable ``--set FIELD=VALUE`` option of the running verbs."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=help_text,
    )


def _add_force_option(parser: argparse.ArgumentParser) -> None:
    """The ``--force`` option of the verbs that write a folder."""
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace the result already in the output folder",
    )


def _global_options(default) -> argparse.ArgumentParser:
    """The options accepted before and after the command (``--debug``).

    The command's copy defaults to SUPPRESS, so that it keeps the value given
    before the command when it is not repeated after it.
    """
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument(
        "--debug",
        action="store_true",
        default=default,
        help="show tracebacks instead of one-line errors",
    )
    return parent


def make_parser() -> argparse.ArgumentParser:
    """The argument parser of ``lwr-safety``."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Sensorless collision detection and redundancy-based reaction on a "
            "7-dof KUKA/DLR LWR (De Luca and Ferrajoli, IROS 2008), on Drake."
        ),
        parents=[_global_options(False)],
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = [_global_options(argparse.SUPPRESS)]

    p_list = sub.add_parser("list", help="list the shipped scenarios", parents=common)
    p_list.set_defaults(func=_cmd_list)

    override_help = (
        "override one scenario field, e.g. --set supervisor.r_relax=3 "
        "(a YAML value; repeatable)"
    )
    p_sim = sub.add_parser(
        "simulate", help="run one scenario and print its metrics", parents=common
    )
    p_sim.add_argument(
        "scenario", metavar="SCENARIO", help="a shipped name or a YAML path"
    )
    _add_set_option(p_sim, override_help)
    p_sim.add_argument(
        "--out", metavar="DIR", help="result folder (default results/<name>)"
    )
    p_sim.add_argument(
        "--meshcat", action="store_true", help="animate the run live in Meshcat"
    )
    p_sim.add_argument(
        "--html", metavar="FILE", help="write a self-contained HTML animation"
    )
    _add_force_option(p_sim)
    p_sim.add_argument("--quiet", action="store_true", help="no progress bar")
    p_sim.set_defaults(func=_cmd_simulate)

    p_rep = sub.add_parser(
        "reproduce",
        help="run the paper's three tests; write Figs. 2-12 and the comparison",
        parents=common,
    )
    p_rep.add_argument(
        "--out",
        metavar="DIR",
        default="reproduction",
        help="output folder (default reproduction)",
    )
    p_rep.add_argument(
        "--no-html", action="store_true", help="skip the HTML animations"
    )
    p_rep.add_argument(
        "--no-hydroelastic",
        action="store_true",
        help="skip the second set of runs with the hydroelastic sphere",
    )
    _add_set_option(
        p_rep, "override a field in every scenario (e.g. simulator.duration=0.5)"
    )
    p_rep.add_argument(
        "--only",
        action="append",
        metavar="SCENARIO",
        help="run only this scenario (repeatable; default the paper's three)",
    )
    _add_force_option(p_rep)
    p_rep.add_argument("--quiet", action="store_true", help="no progress bars")
    p_rep.set_defaults(func=_cmd_reproduce)

    p_sweep = sub.add_parser(
        "sweep",
        help="run a scenario once per value of one field; tabulate and plot",
        parents=common,
    )
    p_sweep.add_argument(
        "scenario", metavar="SCENARIO", help="a shipped name or a YAML path"
    )
    p_sweep.add_argument(
        "field", metavar="FIELD", help="a dotted field, e.g. supervisor.r_relax"
    )
    p_sweep.add_argument(
        "values",
        metavar="VALUE",
        nargs="+",
        help="YAML values (a number for a vector field sets every element)",
    )
    _add_set_option(p_sweep, override_help)
    p_sweep.add_argument(
        "--out",
        metavar="DIR",
        help="where sweep.parquet, sweep.csv and sweep.png go (default "
        "results/sweep_<name>_<field>); a rerun resumes",
    )
    _add_study_options(p_sweep)
    p_sweep.set_defaults(func=_cmd_sweep)

    p_cmp = sub.add_parser(
        "compare",
        help="the paper's three reactions and the reflex baseline on one geometry",
        parents=common,
    )
    p_cmp.add_argument(
        "--base",
        metavar="SCENARIO",
        default="no_relaxation",
        help="the scenario giving arm, sphere, task, gains (default no_relaxation)",
    )
    _add_set_option(p_cmp, override_help)
    p_cmp.add_argument(
        "--out",
        metavar="DIR",
        help="where compare.parquet, compare.csv and compare.png go (default "
        "results/compare); a rerun resumes",
    )
    _add_study_options(p_cmp)
    p_cmp.set_defaults(func=_cmd_compare)
    _add_campaign_parsers(sub, common, override_help)
    return parser


def _error(message: str) -> None:
    # One line, always: multi-line messages (YAML parser errors) are joined.
    print(f"{PROG}: error: {' '.join(message.split())}", file=sys.stderr)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A warning as one line on stderr (the set-up checks' warnings)."""
    simulation = sys.modules.get("lwr_safety.simulation")
    finish = getattr(simulation, "finish_progress_line", None)
    if finish is not None:
        finish()
    text = " ".join(str(message).split())
    print(f"{PROG}: warning: {text}", file=sys.stderr if file is None else file)


def _exit_on_sigterm(signum, frame) -> None:
    # kill, timeout and batch schedulers send SIGTERM: leave through the
    # normal exits, so that a parallel study ends its worker processes.
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    """Runs the command line; returns the exit status."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _exit_on_sigterm)
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            if not args.debug:
                warnings.showwarning = _show_warning
            return args.func(args)
    except (ScenarioError, UsageError) as e:
        if args.debug:
            raise
        _error(str(e))
        return EXIT_USAGE
    except OSError as e:
        if args.debug:
            raise
        detail = e.strerror if e.strerror else str(e)
        name = f" '{e.filename}'" if e.filename else ""
        _error(f"{detail}{name}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        # A progress bar may have left its line open: the message gets its own.
        simulation = sys.modules.get("lwr_safety.simulation")
        if simulation is not None:
            simulation.finish_progress_line()
        _error("interrupted")
        return 130
    except (RuntimeError, ValueError) as e:
        if args.debug:
            raise
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        _error(f"simulation failed: {first} (run with --debug for the traceback)")
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
