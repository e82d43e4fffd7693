"""Running the paper's tests for a reproduction, and the whole reproduction."""

import contextlib
import json
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from lwr_safety import simulation
from lwr_safety.engine import usable_cores
from lwr_safety.output import (
    atomic_folder,
    check_writable_target,
    ensure_writable_dir,
    safe_name,
)
from lwr_safety.reproduce.claims import PAPER_SCENARIOS
from lwr_safety.reproduce.report import (
    COMPARISON_FILE,
    METRICS_FILE,
    SECOND_LABEL,
    animation_file,
    write_comparison,
    write_figures,
    write_metrics_json,
)
from lwr_safety.scenario import ScenarioError, apply_overrides, load_scenario

HYDROELASTIC_OVERRIDE = "obstacle.contact_model=hydroelastic"
"""The override that swaps the point-contact sphere for the hydroelastic one."""


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


_FIGURE_PROCESS_CODE = """\
import json, sys
sys.path[:] = json.loads(sys.argv[1])
import lwr_safety.plotting
from lwr_safety.reproduce.report import _figures_from_saved
job = json.loads(sys.stdin.readline())
written = _figures_from_saved(job["folders"], job["out_dir"])
print(json.dumps([str(path) for path in written]))
"""
"""The second process: this one's import path, then the imports (while the
first runs go on), then one job on stdin: the saved results to draw."""


class _FigureProcess:
    """A second Python process that draws the figures from the saved results.

    Started before the runs, so that its imports overlap them; once the
    results are saved, :meth:`submit` hands it their folders and it draws
    while this process runs the hydroelastic set. A process still running
    when the ``with`` block is left (an error, Ctrl-C) is killed, before the
    output's temporary folder is removed.
    """

    def __init__(self):
        self._process = subprocess.Popen(
            [sys.executable, "-c", _FIGURE_PROCESS_CODE, json.dumps(sys.path)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        if self._process.poll() is None:
            self._process.kill()
        self._process.communicate()

    def submit(self, results: dict, folder: Path) -> None:
        """Hands over the results saved in ``folder`` (by :func:`run_scenarios`)."""
        job = {
            "folders": {name: str(folder / safe_name(name)) for name in results},
            "out_dir": str(folder),
        }
        try:
            self._process.stdin.write(json.dumps(job) + "\n")
            self._process.stdin.flush()
        except BrokenPipeError:
            pass  # it has stopped: figures() says why

    def figures(self) -> list[Path]:
        """The figures written, once the process has drawn them.

        Raises:
            RuntimeError: the process failed (its last line of stderr).
        """
        out, err = self._process.communicate()
        if self._process.returncode != 0:
            lines = err.strip().splitlines()
            why = lines[-1] if lines else f"exit status {self._process.returncode}"
            raise RuntimeError(f"drawing the figures in a second process: {why}")
        sys.stderr.write(err)  # its warnings, if any
        # The list is its last line (an import may have printed before it).
        lines = out.splitlines()
        try:
            return [Path(path) for path in json.loads(lines[-1])]
        except (IndexError, ValueError, TypeError):
            raise RuntimeError(
                "drawing the figures in a second process: it printed no list of figures"
            ) from None


def _figure_process() -> _FigureProcess | None:
    """A :class:`_FigureProcess` on a machine of two or more cores, else None."""
    if usable_cores() < 2:
        return None
    try:
        return _FigureProcess()
    except (OSError, ValueError):  # no interpreter to start: draw here
        return None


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
    results = {}
    for k, scenario in enumerate(scenarios, start=1):
        log(f"[{k}/{len(scenarios)}] {scenario.name}: {scenario.description}")
        html_path = folder / animation_file(scenario.name) if html else None
        result_dir = folder / safe_name(scenario.name)
        try:
            result = simulation.simulate(
                scenario, progress=progress, html_path=html_path
            )
        except simulation.SimulationFailedError as e:
            if e.result is not None:
                e.result.save(result_dir, force=force)
                log(f"      failed {e}; partial result in {result_dir}")
            raise
        result.save(result_dir, force=force)
        stats = result.stats
        log(
            f"      {stats['wall_time']:.1f} s wall, {stats['steps']} steps; "
            f"peak force {result.metrics.peak_contact_force:.1f} N, "
            f"{result.metrics.num_impacts} impacts"
        )
        results[scenario.name] = result
    return results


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
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(atomic_folder(folder, force=force))
        # With a second set of runs to do and a second core, the figures
        # are drawn in a second process meanwhile (entered last, it ends
        # first).
        drawer = _figure_process() if hydroelastic else None
        if drawer is not None:
            stack.enter_context(drawer)
        results = run_scenarios(
            tmp, names, overrides, html=html, progress=progress, log=log
        )
        if drawer is not None:
            drawer.submit(results, tmp)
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
        figures = None
        if drawer is not None:
            try:
                figures = drawer.figures()
            except RuntimeError as e:
                # The results are good: draw them here instead.
                log(f"warning: {e}; drawing the figures in this process")
        if figures is None:
            figures = write_figures(results, tmp)
        write_metrics_json(results, tmp, second)
        write_comparison(results, tmp, second)
    log(
        f"wrote {len(figures)} figures, {METRICS_FILE} and {COMPARISON_FILE} "
        f"in {folder}"
    )
    return results
