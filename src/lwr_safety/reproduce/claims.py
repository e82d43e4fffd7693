"""The paper's claims beside ours: each measured on the runs, with its verdict."""

from lwr_safety import paper
from lwr_safety.formatting import format_value

PAPER_SCENARIOS = tuple(paper.TEST_SCENARIOS.values())
"""The scenarios of the paper's tests 1-3, in order."""

SAME_RUN_TOLERANCE = paper.SAME_RUN_TOLERANCE


def _text(value, unit: str) -> str:
    """A claim's value as the comparison shows it (3 digits, None is n/a)."""
    return format_value(value, unit, digits=3, missing="n/a")


def _ours(claim: paper.Claim, results: dict) -> tuple:
    """(value, text, met, verdict) of one claim on ``results``."""
    value, note = paper.measure(claim, paper.Runs(results))
    unit = (claim.ours_unit or claim.unit) if not isinstance(value, str) else ""
    met, verdict = paper.verdict(claim, value)
    return value, _text(value, unit), met, verdict, note


def comparison_rows(results: dict, second: dict | None = None) -> list[dict]:
    """Every claim of the paper (:data:`lwr_safety.paper.CLAIMS`) beside ours.

    Each claim is measured by its :attr:`~lwr_safety.paper.Claim.measure`.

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

    Raises:
        lwr_safety.paper.MeasurementError: a run of ``results`` lacks what a
            claim needs (e.g. a failed run without metrics), or a claim has
            no measure.
    """
    rows = []
    for c in paper.CLAIMS:
        value, text, met, verdict, note = _ours(c, results)
        row = {
            "test": c.test,
            "key": c.key,
            "what": c.what,
            "paper": c.paper,
            "paper_text": _text(c.paper, c.unit),
            "ours": value,
            "ours_text": text,
            "unit": c.unit,
            "band": paper.band_text(c.band, c.ours_unit or c.unit),
            "met": met,
            "verdict": verdict,
            "note": note,
            "source": c.source,
        }
        if second is not None:
            value2, text2, met2, verdict2, _ = _ours(c, second)
            row["second"] = value2
            row["second_text"] = text2
            row["second_met"], row["second_verdict"] = met2, verdict2
        rows.append(row)
    return rows
