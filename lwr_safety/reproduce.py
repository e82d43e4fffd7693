"""Reproduce the paper: run its three tests, draw Figs. 2-12, compare numbers.

:func:`reproduce` (the command ``lwr-safety reproduce --out DIR``) runs the
scenarios ``no_relaxation``, ``orientation_relaxation`` and ``task_abort``
and writes into ``DIR``:

- ``figNN_<scenario>_<quantity>.png``: the paper's Figs. 2-12 drawn from our
  runs (:func:`lwr_safety.plotting.plot_paper_figure`);
- ``metrics.json``: per scenario, the metrics, the supervisor's transitions
  and the run statistics (the same metrics as in each saved result);
- ``comparison.md``: every number the paper reports in Sect. VI beside ours
  (:func:`comparison_rows`, the paper's values from :mod:`lwr_safety.paper`);
- ``<scenario>_animation.html``: a self-contained Meshcat animation of each
  run (the paper's "accompanying video clip");
- ``<scenario>/``: each result, saved with
  :meth:`lwr_safety.results.SimulationResult.save`.
"""

import errno
import json
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from lwr_safety import paper
from lwr_safety.metrics import REST_FRACTION, REST_SPEED, position_error
from lwr_safety.output import (
    atomic_folder,
    check_writable_target,
    probe_writable,
    safe_name,
)
from lwr_safety.scenario import ScenarioError, apply_overrides, load_scenario

PAPER_SCENARIOS = tuple(paper.TEST_SCENARIOS.values())
"""The scenarios of the paper's tests 1-3, in order."""

METRICS_FILE = "metrics.json"
COMPARISON_FILE = "comparison.md"

SAME_RUN_TOLERANCE = 1.0e-4
"""Two runs "behave the same" while their joint positions differ by less (rad)."""


def animation_file(scenario_name: str) -> str:
    """The file name of a scenario's HTML animation (the name made safe)."""
    return f"{safe_name(scenario_name)}_animation.html"


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def ensure_writable_dir(path) -> Path:
    """Creates the folder ``path`` if needed and checks that it is writable.

    Raises:
        OSError: the folder cannot be created or written (e.g. it is a file,
            or permission is denied), with a message naming it.
    """
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise OSError(
            errno.ENOTDIR, f"output folder '{folder}' exists and is not a folder"
        )
    probe_writable(folder, folder)
    return folder


def run_scenarios(
    out_dir,
    names: Sequence[str] = PAPER_SCENARIOS,
    overrides: Sequence[str] = (),
    html: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = _log,
    force: bool = False,
) -> dict:
    """Runs scenarios and saves each result in ``out_dir/<name>/``.

    Each result is saved atomically (:meth:`SimulationResult.save`), in a
    folder named after the scenario made safe
    (:func:`lwr_safety.output.safe_name`: nothing is written outside
    ``out_dir``). Every result folder is checked before the first run.

    Args:
        out_dir: the output folder.
        names: the scenarios (names or YAML paths).
        overrides: ``field=value`` overrides applied to every scenario (e.g.
            a shorter ``simulator.duration``).
        html: write each run's HTML animation into ``out_dir``.
        progress: draw a progress bar of simulated time on stderr.
        log: where the one-line announcements go.
        force: replace results already in ``out_dir``.

    Returns:
        The results, by scenario name, in run order.

    Raises:
        ScenarioError: a bad name, override or field, before any run.
        OSError: ``out_dir`` cannot be written, or holds a result for one of
            the scenarios and ``force`` is False, before any run.
        lwr_safety.simulation.SimulationFailedError: a run failed; its
            partial result is saved, marked partial, in its folder.
    """
    if isinstance(names, str):
        raise ScenarioError(
            f"names must be a list of scenario names or paths, got the text {names!r}"
        )
    scenarios = [
        apply_overrides(load_scenario(name), list(overrides)) for name in names
    ]
    folder = ensure_writable_dir(out_dir)
    for scenario in scenarios:
        check_writable_target(folder / safe_name(scenario.name), force=force)
    # Imported only now: a bad input is reported before Drake's diagram loads.
    from lwr_safety.simulation import SimulationFailedError, simulate

    results = {}
    for k, scenario in enumerate(scenarios, start=1):
        log(f"[{k}/{len(scenarios)}] {scenario.name}: {scenario.description}")
        html_path = folder / animation_file(scenario.name) if html else None
        result_dir = folder / safe_name(scenario.name)
        try:
            result = simulate(scenario, progress=progress, html_path=html_path)
        except SimulationFailedError as e:
            if e.result is not None:
                e.result.save(result_dir, force=force)
                log(f"      failed {e}; partial result in {result_dir}")
            raise
        result.save(result_dir, force=force)
        stats = result.stats
        log(
            f"      {stats['wall_time']:.1f} s wall, {stats['steps']} steps; "
            f"peak force {result.metrics['peak_contact_force']:.1f} N, "
            f"{result.metrics['num_impacts']} impacts"
        )
        results[scenario.name] = result
    return results


def write_figures(results: dict, out_dir) -> list[Path]:
    """Writes one PNG per paper figure whose scenario is in ``results``."""
    from lwr_safety.plotting import plot_paper_figure

    folder = Path(out_dir)
    written = []
    for fig_spec in paper.FIGURES:
        result = results.get(fig_spec.scenario)
        if result is None:
            continue
        fig = plot_paper_figure(result, fig_spec.number)
        path = folder / fig_spec.file_name
        fig.savefig(path, dpi=110)
        written.append(path)
    return written


def _per_scenario(results: dict) -> dict:
    return {
        name: {
            "description": result.scenario.description,
            "metrics": result.metrics,
            "transitions": result.transitions,
            "stats": result.stats,
        }
        for name, result in results.items()
    }


def metrics_payload(results: dict, second: dict | None = None) -> dict:
    """What ``metrics.json`` holds: per scenario metrics, transitions, stats.

    With ``second`` (the hydroelastic runs), a ``hydroelastic`` entry holds
    theirs, and each comparison row its second verdict.
    """
    payload = {
        "paper": "De Luca and Ferrajoli, IROS 2008, Sect. VI",
        "scenarios": _per_scenario(results),
        "comparison": comparison_rows(results, second),
    }
    if second is not None:
        payload[SECOND_LABEL] = _per_scenario(second)
    return payload


def write_metrics_json(results: dict, out_dir, second: dict | None = None) -> Path:
    """Writes ``metrics.json`` (see :func:`metrics_payload`)."""
    path = Path(out_dir) / METRICS_FILE
    path.write_text(json.dumps(metrics_payload(results, second), indent=2) + "\n")
    return path


# ---------------------------------------------------------------- comparison


def _impacts_on(metrics: dict, link: str) -> list[dict]:
    return [i for i in metrics["impacts"] if link in i["links"]]


def _describe_impacts(metrics: dict) -> str:
    impacts = metrics["impacts"]
    if not impacts:
        return "no impact"
    parts = [
        f"{i['start']:.3f}-{i['end']:.3f} s on {', '.join(i['links'])} "
        f"({i['peak_force']:.1f} N)"
        for i in impacts
    ]
    return f"{len(impacts)}: " + "; ".join(parts)


def _fmt(value, unit: str = "", digits: int = 3) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, str):
        return f"{value} {unit}".strip()
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        text = str(value)
    else:
        text = f"{value:.{digits}g}"
    return f"{text} {unit}".strip()


def _ratio(a, b):
    if a is None or b is None or b == 0:
        return None
    return a / b


def _first_divergence(a, b, tolerance: float = SAME_RUN_TOLERANCE):
    """The first time (s) two runs' joint positions differ by > tolerance."""
    n = min(len(a.logs["time"]), len(b.logs["time"]))
    diff = np.max(np.abs(a.logs["q"][:n] - b.logs["q"][:n]), axis=1)
    hits = np.flatnonzero(diff > tolerance)
    return float(a.logs["time"][hits[0]]) if hits.size else None


def _test1(r) -> dict:
    m = r.metrics
    on4 = _impacts_on(m, "link 4")
    low, high = paper.MAJOR_IMPACTS_WINDOW
    major = [i for i in on4 if low <= i["start"] <= high]
    link5_after = paper.LINK5_WINDOW[0]
    on5 = [i for i in _impacts_on(m, "link 5") if i["start"] >= link5_after]
    aborted = m["abort_time"] is not None
    first = m["impacts"][0] if m["impacts"] else None
    out = {
        "full_task": (
            "no" if aborted else "yes",
            f"modes visited: {', '.join(m['modes_visited'])}; final position "
            f"error {m['final_position_error'] * 1e3:.2f} mm",
        ),
        "first_contact": (
            first["start"]
            if first is not None and first["links"] == ["link 4"]
            else ("no impact" if first is None else "not on link 4"),
            "no impact"
            if first is None
            else f"start of the first impact, on {', '.join(first['links'])}",
        ),
        "major_impacts": (
            len(major),
            f"impacts on link 4 starting in {low:g}-{high:g} s; all impacts: "
            f"{_describe_impacts(m)}",
        ),
        "major_impacts_window": (
            f"{major[0]['start']:.3f}-{major[-1]['end']:.3f} s" if major else "n/a",
            "first to last contact of the major impacts",
        ),
        "peak_force": (
            m["peak_contact_force"],
            f"at t = {m['peak_contact_force_time']:.3f} s",
        ),
        "contact_speed": _contact_speed_row(m),
        "link5_impact": (
            on5[0]["start"] if on5 else "none",
            f"start of the first contact involving link 5 after {link5_after:g} s",
        ),
    }
    if on5:
        window = (r.logs["time"] >= on5[0]["start"]) & (
            r.logs["time"] <= on5[-1]["end"] + 0.05
        )
        peak5 = float(np.max(np.abs(r.logs["residual"][window, 4])))
        r_low5 = r.scenario.supervisor.r_low[4]
        out["link5_residual"] = (
            f"peak |r_5| {peak5:.2f} Nm",
            f"r_low,5 = {r_low5:g} Nm, during the link-5 contacts + 50 ms",
        )
    else:
        out["link5_residual"] = ("no link-5 impact", "")
    return out


def _contact_speed_row(m) -> tuple:
    return (
        m["contact_speed_at_peak_force"],
        "speed of the arm's contact point at the peak force; at the start of "
        f"that impact {_fmt(m['contact_speed_at_peak_impact'], 'm/s')}, the "
        f"largest during it {_fmt(m['max_contact_speed_at_peak_impact'], 'm/s')}; "
        f"approach (normal) speed at its start "
        f"{_fmt(m['approach_speed_at_peak_impact'], 'm/s')}",
    )


def _test2(r) -> dict:
    m = r.metrics
    on4 = _impacts_on(m, "link 4")
    on5 = _impacts_on(m, "link 5")
    only4 = all(i["links"] == ["link 4"] for i in m["impacts"])
    return {
        "impacts": (
            len(on4) if only4 else "not only link 4",
            f"{'only link 4' if only4 else 'not only link 4'}; {_describe_impacts(m)}",
        ),
        "peak_force": (
            m["peak_contact_force"],
            f"at t = {m['peak_contact_force_time']:.3f} s",
        ),
        "contact_speed": _contact_speed_row(m),
        "no_link5": (
            "none" if not on5 else ", ".join(f"at {i['start']:.3f} s" for i in on5),
            "",
        ),
        "peak_orientation_error": (
            m["peak_orientation_geodesic_deg"],
            "geodesic angle between the desired and actual orientations; the "
            "largest single roll, pitch or yaw error (the curves of the paper's "
            f"Fig. 7) {m['peak_orientation_angle_deg']:.1f} deg",
        ),
        "orientation_recovered": (
            m["final_orientation_geodesic_deg"],
            "geodesic angle between the desired and actual orientations at the "
            "end of the run",
        ),
    }


def _test3(r, r2) -> dict:
    m = r.metrics
    on4 = _impacts_on(m, "link 4")
    out = {
        "impacts": (
            len(on4)
            if all(i["links"] == ["link 4"] for i in m["impacts"])
            else "not only link 4",
            _describe_impacts(m),
        ),
    }
    if r2 is not None:
        t_div = _first_divergence(r, r2)
        out["same_as_test2_until"] = (
            t_div if t_div is not None else "never diverges",
            f"first time the joint positions of tests 2 and 3 differ by > "
            f"{SAME_RUN_TOLERANCE:g} rad",
        )
    else:
        out["same_as_test2_until"] = (paper.NOT_RUN, "test 2 not run")
    if m["abort_time"] is not None:
        joint, t_abort, k = m["abort_joint"], m["abort_time"], m["abort_impact"]
        where = f"during impact {k}" if k is not None else "outside any impact"
        out["abort_joint"] = (
            joint,
            f"r_{joint} = {m['abort_residual']:.2f} Nm at t = {t_abort:.3f} s, {where}",
        )
        out["abort_impact"] = (
            k if k is not None else "outside any impact",
            f"abort at t = {t_abort:.3f} s; {_describe_impacts(m)}",
        )
    else:
        out["abort_joint"] = ("never aborted", "")
        out["abort_impact"] = ("never aborted", "")
    out["rest_time"] = (
        m["rest_time"],
        f"every joint speed stays below {REST_SPEED:g} rad/s from then on "
        f"(the absolute criterion; the relative one is the next row); abort at "
        f"{_fmt(m['abort_time'], 's')}",
    )
    rest = m["rest_time_relative"]
    out["rest_delay"] = (
        None if rest is None else rest - m["abort_time"],
        "from the abort to the time every joint speed stays below "
        f"{REST_FRACTION * 100:g} % of its own post-abort peak"
        + ("" if rest is None else f" (t = {rest:.3f} s)"),
    )
    if rest is not None:
        time = r.logs["time"]
        e_p = np.linalg.norm(position_error(r.logs), axis=1)
        e_rest = float(np.interp(rest, time, e_p))
        out["position_error_grows"] = (
            "keeps growing" if e_p[-1] > e_rest else "does not grow",
            f"|e_p| {e_rest:.3f} m at rest, {e_p[-1]:.3f} m at the end",
        )
    else:
        out["position_error_grows"] = ("the arm does not come to rest", "")
    out["gravity_torque"] = (
        m["final_torque_minus_gravity"],
        f"max_i |tau_i - g_i(q)| (Nm) at the end; final joint speed "
        f"{m['final_joint_speed']:.2g} rad/s",
    )
    return out


def _ours(results: dict) -> dict:
    """Our (value, note) of every claim, by test number then claim key."""
    r1 = results.get(paper.TEST_SCENARIOS[1])
    r2 = results.get(paper.TEST_SCENARIOS[2])
    r3 = results.get(paper.TEST_SCENARIOS[3])
    ours = {
        1: _test1(r1) if r1 is not None else {},
        2: _test2(r2) if r2 is not None else {},
        3: _test3(r3, r2) if r3 is not None else {},
        0: {},
    }
    if r1 is not None and r2 is not None:
        m1, m2 = r1.metrics, r2.metrics
        ours[0] = {
            "force_ratio": (
                _ratio(m2["peak_contact_force"], m1["peak_contact_force"]),
                "peak contact force of test 2 / test 1",
            ),
            "orientation_ratio": (
                _ratio(
                    m2["peak_orientation_geodesic_deg"],
                    m1["peak_orientation_geodesic_deg"],
                ),
                "geodesic orientation error of test 2 / test 1 (ratio of the "
                "largest single roll, pitch or yaw errors: "
                + _fmt(
                    _ratio(
                        m2["peak_orientation_angle_deg"],
                        m1["peak_orientation_angle_deg"],
                    ),
                    "",
                )
                + ")",
            ),
            "position_ratio": (
                _ratio(m1["peak_position_error"], m2["peak_position_error"]),
                f"peak |e_p|: {m1['peak_position_error'] * 1e3:.2f} mm (test 1), "
                f"{m2['peak_position_error'] * 1e3:.2f} mm (test 2)",
            ),
        }
    return ours


def comparison_rows(results: dict, second: dict | None = None) -> list[dict]:
    """Every claim of the paper (:data:`lwr_safety.paper.CLAIMS`) beside ours.

    Args:
        results: results by scenario name; claims of a test not in it say
            "not run".
        second: optional results of the same tests under a second set-up
            (e.g. the hydroelastic sphere), by the same scenario names; each
            row then also holds ``second``, ``second_text``,
            ``second_verdict`` and ``second_met``.

    Returns:
        Dicts with ``test``, ``key``, ``what``, ``paper``, ``ours`` (numbers
        or short texts), ``ours_text`` (formatted with its unit), ``unit``,
        ``band`` (in words), ``met`` (True, False, or None where the claim
        has no band or was not run) and ``verdict`` (in words), ``note`` (how
        ours was measured) and ``source`` (where in the paper).
    """
    ours = _ours(results)
    extra = _ours(second) if second is not None else None
    rows = []
    for c in paper.CLAIMS:
        value, note = ours[c.test].get(c.key, (paper.NOT_RUN, ""))
        unit = (c.ours_unit or c.unit) if not isinstance(value, str) else ""
        met, verdict = paper.verdict(c, value)
        row = {
            "test": c.test,
            "key": c.key,
            "what": c.what,
            "paper": c.paper,
            "paper_text": _fmt(c.paper, c.unit),
            "ours": value,
            "ours_text": _fmt(value, unit),
            "unit": c.unit,
            "band": paper.band_text(c.band, c.ours_unit or c.unit),
            "met": met,
            "verdict": verdict,
            "note": note,
            "source": c.source,
        }
        if extra is not None:
            value2, _ = extra[c.test].get(c.key, (paper.NOT_RUN, ""))
            unit2 = (c.ours_unit or c.unit) if not isinstance(value2, str) else ""
            row["second"] = value2
            row["second_text"] = _fmt(value2, unit2)
            row["second_met"], row["second_verdict"] = paper.verdict(c, value2)
        rows.append(row)
    return rows


def _versions() -> str:
    from importlib import metadata

    import lwr_safety

    try:
        drake = metadata.version("drake")
    except metadata.PackageNotFoundError:
        drake = "unknown"
    return f"lwr_safety {lwr_safety.__version__}, Drake {drake}"


SECOND_LABEL = "hydroelastic"
"""The label of the second set-up's columns in comparison.md."""


def _contact_label(results: dict) -> str:
    """The sphere's contact model(s) of the runs, for the summary line."""
    names = {"point": "Point-contact", "hydroelastic": "Hydroelastic"}
    models = sorted({r.scenario.obstacle.contact_model for r in results.values()})
    return " and ".join(names.get(m, m) for m in models) or "No"


def _summary(rows: list[dict], key: str) -> str:
    banded = [row for row in rows if row[key] is not None]
    met = sum(bool(row[key]) for row in banded)
    return f"{met} of {len(banded)} banded claims met"


def comparison_markdown(
    results: dict, tests: Iterable[int] | None = None, second: dict | None = None
) -> str:
    """The comparison table (Markdown) of :func:`comparison_rows`.

    Args:
        results: results by scenario name.
        tests: only the claims of these tests (1, 2, 3; 0 for the ratios
            between tests 1 and 2); default all.
        second: results of the same tests with the hydroelastic sphere, for
            two more columns; None for none.
    """
    names = {0: "1 vs 2", **{k: f"{k} ({v})" for k, v in paper.TEST_SCENARIOS.items()}}
    header = ["test", "quantity", "paper", "ours", "band", "verdict"]
    if second is not None:
        header += [f"ours, {SECOND_LABEL}", f"verdict, {SECOND_LABEL}"]
    header += ["how ours is measured", "paper source"]
    order = [1, 2, 3, 0]
    rows = sorted(
        comparison_rows(results, second), key=lambda row: order.index(row["test"])
    )
    if tests is not None:
        wanted = set(tests)
        rows = [row for row in rows if row["test"] in wanted]
    lines = [
        "# The paper's numbers beside ours",
        "",
        "De Luca and Ferrajoli, IROS 2008, Sect. VI (Simulink) beside lwr_safety "
        "(Drake), written by `lwr-safety reproduce` "
        "(`lwr_safety.reproduce.comparison_markdown`); every number in the "
        "*ours* columns is computed from the logs of the runs named here. "
        "Test 1's bands are the targets its scene was calibrated on "
        "(`lwr_safety.scene_search`); tests 2 and 3 ran on that scene with no "
        "further tuning, so their verdicts score predictions.",
        "",
        f"Versions: {_versions()}.",
        "",
        f"{_contact_label(results)} sphere: {_summary(rows, 'met')}."
        + (
            f" {SECOND_LABEL.capitalize()} sphere: {_summary(rows, 'second_met')}."
            if second is not None
            else ""
        ),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for row in rows:
        cells = [
            names[row["test"]],
            row["what"],
            row["paper_text"],
            row["ours_text"],
            row["band"],
            row["verdict"],
        ]
        if second is not None:
            cells += [row["second_text"], row["second_verdict"]]
        cells += [row["note"], row["source"]]
        lines.append(
            "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"
        )
    lines += ["", "Run statistics:", ""]
    lines += [
        "| scenario | wall time | real-time factor | integrator steps |",
        "|---|---|---|---|",
    ]
    runs = list(results.items())
    if second is not None:
        runs += [(f"{name} ({SECOND_LABEL})", r) for name, r in second.items()]
    for name, result in runs:
        s = result.stats
        rtf = s.get("real_time_factor")
        lines.append(
            f"| {name} | {s['wall_time']:.1f} s | "
            f"{'n/a' if rtf is None else f'{rtf:.2f}'} | {s['steps']} |"
        )
    return "\n".join(lines) + "\n"


def write_comparison(results: dict, out_dir, second: dict | None = None) -> Path:
    """Writes ``comparison.md``."""
    path = Path(out_dir) / COMPARISON_FILE
    path.write_text(comparison_markdown(results, second=second))
    return path


def expected_files(
    names: Iterable[str] = PAPER_SCENARIOS, html: bool = True
) -> list[str]:
    """The files :func:`reproduce` writes (relative to its folder)."""
    names = list(names)
    files = [f.file_name for f in paper.FIGURES if f.scenario in names]
    files += [METRICS_FILE, COMPARISON_FILE]
    if html:
        files += [animation_file(n) for n in names]
    return files


HYDROELASTIC_OVERRIDE = "obstacle.contact_model=hydroelastic"
"""The override that swaps the point-contact sphere for the hydroelastic one."""


def reproduce(
    out_dir,
    names: Sequence[str] = PAPER_SCENARIOS,
    overrides: Sequence[str] = (),
    html: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = _log,
    hydroelastic: bool = True,
    force: bool = False,
) -> dict:
    """Runs the paper's tests and writes figures, metrics, table, animations.

    The folder is written atomically (:func:`lwr_safety.output.atomic_folder`):
    everything goes into a temporary folder beside ``out_dir``, renamed to
    ``out_dir`` once the comparison is written, so that an interrupted or
    failed run leaves ``out_dir`` as it was; a second run into the same
    folder at the same time is refused.

    Args:
        out_dir: the output folder (created; its parents too).
        names: the scenarios to run (default the paper's three).
        overrides: ``field=value`` overrides applied to every scenario.
        html: write the HTML animations.
        progress: draw progress bars on stderr.
        log: where the per-scenario announcements go.
        hydroelastic: also run every scenario with the compliant
            hydroelastic sphere on the same scene (saved in
            ``out_dir/hydroelastic/``), as two more columns of the
            comparison, so that a reader sees which claims survive the
            contact model.
        force: replace an earlier output in ``out_dir`` (without it, a
            folder holding one is refused before any run).

    Returns:
        The results, by scenario name.

    Raises:
        ScenarioError: a bad name, override or field, before any run.
        OSError: ``out_dir`` cannot be written, holds an earlier output and
            ``force`` is False, or another run is writing it.
    """
    folder = Path(out_dir)
    if isinstance(names, str):
        raise ScenarioError(
            f"names must be a list of scenario names or paths, got the text {names!r}"
        )
    # Every input is checked before the first run.
    for name in names:
        apply_overrides(load_scenario(name), list(overrides))
        if hydroelastic:
            apply_overrides(load_scenario(name), [*overrides, HYDROELASTIC_OVERRIDE])
    check_writable_target(folder, force=force)
    with atomic_folder(folder, force=force) as tmp:
        results = run_scenarios(
            tmp, names, overrides, html=html, progress=progress, log=log
        )
        second = None
        if hydroelastic:
            second = run_scenarios(
                tmp / SECOND_LABEL,
                names,
                [*overrides, HYDROELASTIC_OVERRIDE],
                html=False,
                progress=progress,
                log=log,
            )
        figures = write_figures(results, tmp)
        write_metrics_json(results, tmp, second)
        write_comparison(results, tmp, second)
    log(
        f"wrote {len(figures)} figures, {METRICS_FILE} and {COMPARISON_FILE} "
        f"in {folder}"
    )
    return results
