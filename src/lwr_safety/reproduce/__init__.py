"""Reproduce the paper: run its three tests, draw Figs. 2-12, compare numbers.

:func:`reproduce` (the command ``lwr-safety reproduce --out DIR``) runs the
scenarios ``no_relaxation``, ``orientation_relaxation`` and ``task_abort``
and writes into ``DIR``:

- ``figNN_<scenario>_<quantity>.png``: the paper's Figs. 2-12 drawn from our
  runs (:func:`lwr_safety.plotting.plot_paper_figure`);
- ``estimate_<scenario>.png``: the contact estimator's force (magnitude,
  direction) and link against the plant's over time
  (:func:`lwr_safety.plotting.plot_contact_estimate`), for each run that
  has the estimator;
- ``metrics.json``: per scenario, the metrics, the supervisor's transitions
  and the run statistics (the same metrics as in each saved result);
- ``comparison.md``: every number the paper reports in Sect. VI beside ours
  (:func:`comparison_rows`, the paper's values from :mod:`lwr_safety.paper`);
- ``<scenario>_animation.html``: a self-contained Meshcat animation of each
  run (the paper's "accompanying video clip");
- ``<scenario>/``: each result, saved with
  :meth:`lwr_safety.results.SimulationResult.save`.
"""

from lwr_safety.output import ensure_writable_dir
from lwr_safety.reproduce.claims import (
    PAPER_SCENARIOS,
    SAME_RUN_TOLERANCE,
    comparison_rows,
)
from lwr_safety.reproduce.report import (
    COMPARISON_FILE,
    METRICS_FILE,
    SECOND_LABEL,
    animation_file,
    comparison_markdown,
    estimate_file,
    expected_files,
    metrics_payload,
    write_comparison,
    write_figures,
    write_metrics_json,
)
from lwr_safety.reproduce.run import HYDROELASTIC_OVERRIDE, reproduce, run_scenarios

__all__ = [
    "COMPARISON_FILE",
    "HYDROELASTIC_OVERRIDE",
    "METRICS_FILE",
    "PAPER_SCENARIOS",
    "SAME_RUN_TOLERANCE",
    "SECOND_LABEL",
    "animation_file",
    "comparison_markdown",
    "comparison_rows",
    "ensure_writable_dir",
    "estimate_file",
    "expected_files",
    "metrics_payload",
    "reproduce",
    "run_scenarios",
    "write_comparison",
    "write_figures",
    "write_metrics_json",
]
