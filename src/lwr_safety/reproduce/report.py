"""The report of a reproduction: figures, ``metrics.json``, ``comparison.md``."""

import json
from collections.abc import Iterable
from pathlib import Path

from lwr_safety import paper
from lwr_safety.output import safe_name, write_figure
from lwr_safety.reproduce.claims import PAPER_SCENARIOS, comparison_rows

METRICS_FILE = "metrics.json"
COMPARISON_FILE = "comparison.md"

SECOND_LABEL = "hydroelastic"
"""The label of the second set-up's columns in comparison.md."""


def animation_file(scenario_name: str) -> str:
    """The file name of a scenario's HTML animation (the name made safe)."""
    return f"{safe_name(scenario_name)}_animation.html"


def estimate_file(scenario_name: str) -> str:
    """The file name of a scenario's contact-estimate figure."""
    return f"estimate_{safe_name(scenario_name)}.png"


def write_figures(results: dict, out_dir) -> list[Path]:
    """Writes one PNG per paper figure whose scenario is in ``results``.

    And, for each result with the contact estimator, its estimate figure.
    """
    from lwr_safety.plotting import plot_contact_estimate, plot_paper_figure

    folder = Path(out_dir)
    written = []
    for fig_spec in paper.FIGURES:
        result = results.get(fig_spec.scenario)
        if result is None:
            continue
        path = folder / fig_spec.file_name
        written.append(write_figure(plot_paper_figure(result, fig_spec.number), path))
    for name, result in results.items():
        if "contact_link_estimate" in result.logs:
            path = folder / estimate_file(name)
            written.append(write_figure(plot_contact_estimate(result), path))
    return written


def _figures_from_saved(folders: dict, out_dir) -> list[Path]:
    """:func:`write_figures` of the results saved in ``folders`` (by name).

    What the second process of :func:`lwr_safety.reproduce.reproduce` runs:
    a result read back from its folder draws the same figure as the one in
    memory.
    """
    from lwr_safety.results import SimulationResult

    results = {name: SimulationResult.load(path) for name, path in folders.items()}
    return write_figures(results, out_dir)


def _per_scenario(results: dict) -> dict:
    return {
        name: {
            "description": result.scenario.description,
            "metrics": {} if result.metrics is None else result.metrics.as_dict(),
            "transitions": [t.as_dict() for t in result.transitions],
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


def _versions() -> str:
    from importlib import metadata

    import lwr_safety

    try:
        drake = metadata.version("drake")
    except metadata.PackageNotFoundError:
        drake = "unknown"
    return f"lwr_safety {lwr_safety.__version__}, Drake {drake}"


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
    names: Iterable[str] = PAPER_SCENARIOS, html: bool = True, estimates: bool = True
) -> list[str]:
    """The files :func:`reproduce` writes (relative to its folder).

    ``estimates``: the runs have the contact estimator (the default).
    """
    names = list(names)
    files = [f.file_name for f in paper.FIGURES if f.scenario in names]
    if estimates:
        files += [estimate_file(n) for n in names]
    files += [METRICS_FILE, COMPARISON_FILE]
    if html:
        files += [animation_file(n) for n in names]
    return files
