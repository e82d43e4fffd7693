"""Studies beyond the paper: parameter sweeps and a comparison of strategies.

For the researcher who changes a gain or a threshold and wants to see what
happens::

    from lwr_safety.study import sweep, compare_strategies, plot_sweep
    rows = sweep("orientation_relaxation", "supervisor.r_relax", [2.5, 3, 4, 6])
    plot_sweep(rows, "value", ["peak_contact_force", "peak_position_error"])
    rows = compare_strategies("no_relaxation")   # the paper's three + reflex
    rows = sweep("task_abort", "supervisor.r_abort", [4, 5, 6, 8],
                 scheduler="tcp://10.0.0.5:8786", out="results/abort")

Every run is an ordinary :func:`lwr_safety.simulation.simulate` of a copy of
the scenario with one field overridden (through
:func:`lwr_safety.scenario.apply_overrides`, so a bad field or value is a
:class:`~lwr_safety.scenario.ScenarioError` naming the field, raised before
any simulation starts). Each run gives one row: a flat dict of the value and
the run's key metrics (:data:`ROW_KEYS`, units in :data:`ROW_UNITS`), ready
for :func:`write_table` (CSV) and :func:`plot_sweep`.

The runs go through :func:`lwr_safety.engine.run_tasks` (re-exported here
with :func:`~lwr_safety.engine.task_key`): on Dask distributed, a local
cluster of one worker process per core by default or any cluster by its
scheduler's address; with ``out``, a table that grows as the runs finish and
a study that resumes where it stopped. A run that fails gives a row with its
``error`` and the others go on.

The rows carry a comparison with the ISO/TS 15066 limit for transient contact
with a person's upper arm or elbow (:data:`ISO_TS_15066_UPPER_ARM_ELBOW`).
It is a reference line only; see the caveat there.
"""

from lwr_safety.engine import ENGINE_COLUMNS, failed_rows, run_tasks, task_key
from lwr_safety.study.runner import (
    check_jobs,
    compare_strategies,
    run_scenario,
    sweep,
)
from lwr_safety.study.specs import (
    ISO_CAVEAT,
    ISO_TS_15066_UPPER_ARM_ELBOW,
    STRATEGIES,
    STRATEGY_FIELDS,
    strategy_scenarios,
    sweep_scenarios,
)
from lwr_safety.study.tables import (
    ROW_KEYS,
    ROW_UNITS,
    format_table,
    row_from_result,
    write_table,
)


def __getattr__(name: str):
    # The plots live in lwr_safety.plotting, which reads this package's
    # constants: imported on first use, so that either imports first.
    if name in ("plot_sweep", "DEFAULT_PLOT_KEYS"):
        from lwr_safety import plotting

        return getattr(plotting, name)
    raise AttributeError(f"module 'lwr_safety.study' has no attribute {name!r}")


__all__ = [
    "DEFAULT_PLOT_KEYS",
    "ENGINE_COLUMNS",
    "ISO_CAVEAT",
    "ISO_TS_15066_UPPER_ARM_ELBOW",
    "ROW_KEYS",
    "ROW_UNITS",
    "STRATEGIES",
    "STRATEGY_FIELDS",
    "check_jobs",
    "compare_strategies",
    "failed_rows",
    "format_table",
    "plot_sweep",
    "row_from_result",
    "run_scenario",
    "run_tasks",
    "strategy_scenarios",
    "sweep",
    "sweep_scenarios",
    "task_key",
    "write_table",
]
