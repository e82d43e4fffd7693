"""The paper's reported numbers and figures, as data, with their provenance.

De Luca and Ferrajoli, "Exploiting Robot Redundancy in Collision Detection
and Reaction", IROS 2008. Every value below is read off the paper (Sect. VI,
"Simulation results", and the captions of Figs. 2-12); the ``source`` of each
says where. These numbers only ever appear *beside* ours (in
``comparison.md`` written by :mod:`lwr_safety.reproduce`), never in place of
them. Each :class:`Claim` carries the function that measures ours from the
runs (:attr:`Claim.measure`): a claim whose test was not run is "not run",
and a run that lacks what a claim needs is an error
(:class:`MeasurementError`), never a silent gap.

The paper's three tests are the shipped scenarios ``no_relaxation`` (test 1),
``orientation_relaxation`` (test 2) and ``task_abort`` (test 3).
"""

import dataclasses as dc
from collections.abc import Callable, Mapping

import numpy as np

from lwr_safety.formatting import format_value
from lwr_safety.metrics import REST_FRACTION, REST_SPEED, Metrics, position_error

TEST_SCENARIOS = {
    1: "no_relaxation",
    2: "orientation_relaxation",
    3: "task_abort",
}
"""The paper's test number -> the shipped scenario that reproduces it."""

SCENARIO_TITLES = {
    "no_relaxation": "No task relaxation",
    "orientation_relaxation": "Orientation task relaxation",
    "task_abort": "Full task relaxation",
}
"""The paper's own names of the three tests (the figure captions' prefixes)."""


@dc.dataclass(frozen=True)
class Figure:
    """One of the paper's result figures.

    Attributes:
        number: the figure number in the paper (2-12).
        scenario: the shipped scenario of the test it belongs to.
        quantity: what it plots: ``position_errors``, ``orientation_errors``,
            ``residuals`` or ``torques``.
        caption: the paper's caption.
        time_window: the plotted time interval (s), or None for the whole
            run.
        joints: the 1-based joints plotted (residuals and torques).
    """

    number: int
    scenario: str
    quantity: str
    caption: str
    time_window: tuple[float, float] | None = None
    joints: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)

    @property
    def file_name(self) -> str:
        """The PNG file name, e.g. ``fig02_no_relaxation_position_errors.png``."""
        return f"fig{self.number:02d}_{self.scenario}_{self.quantity}.png"


_EXPANDED = (0.2, 0.8)

FIGURES = (
    Figure(
        2, "no_relaxation", "position_errors", "No task relaxation: Position errors"
    ),
    Figure(
        3,
        "no_relaxation",
        "orientation_errors",
        "No task relaxation: Orientation errors",
    ),
    Figure(
        4,
        "no_relaxation",
        "residuals",
        "No task relaxation: Residuals (expanded view for t in [0.2, 0.8] s)",
        time_window=_EXPANDED,
    ),
    Figure(5, "no_relaxation", "torques", "No task relaxation: Control torques"),
    Figure(
        6,
        "orientation_relaxation",
        "position_errors",
        "Orientation task relaxation: Position errors",
    ),
    Figure(
        7,
        "orientation_relaxation",
        "orientation_errors",
        "Orientation task relaxation: Orientation errors",
    ),
    Figure(
        8,
        "orientation_relaxation",
        "residuals",
        "Orientation task relaxation: Residuals (expanded view for t in [0.2, 0.8] s)",
        time_window=_EXPANDED,
    ),
    Figure(
        9,
        "orientation_relaxation",
        "torques",
        "Orientation task relaxation: Control torques",
    ),
    Figure(
        10, "task_abort", "position_errors", "Full task relaxation: Position errors"
    ),
    Figure(11, "task_abort", "residuals", "Full task relaxation: Residuals"),
    Figure(
        12,
        "task_abort",
        "torques",
        "Full task relaxation: Control torques for joints 1 to 3",
        joints=(1, 2, 3),
    ),
)
"""The paper's result figures (Sect. VI), in order."""


def figure(number: int) -> Figure:
    """The paper's figure ``number`` (2-12)."""
    for fig in FIGURES:
        if fig.number == number:
            return fig
    raise KeyError(f"the paper has no result figure {number}; it has 2-12")


@dc.dataclass(frozen=True)
class Claim:
    """One thing the paper reports about a test.

    Attributes:
        key: a short identifier, unique within the test.
        test: the paper's test number (1, 2, 3), or 0 for a comparison
            between tests.
        what: the quantity, in words.
        paper: the paper's value, as the paper states it (a number, or a
            short text when the paper gives no number).
        unit: the unit of ``paper`` (SI, or "deg" for angles as the paper
            gives them), or "" for counts, ratios and words.
        source: where in the paper.
        quote: the paper's words.
        band: how close ours must come for the claim to be met, or None
            when the paper's words give nothing to measure against:
            ``("relative", f)``: within f x the paper's value;
            ``("absolute", a)``: within +-a (the claim's unit);
            ``("range", low, high)``: ours in [low, high];
            ``("at_least", low)`` or ``("at_most", high)``;
            ``("equal",)``: the same count or word. Test 1's bands are the
            calibration targets of :mod:`lwr_safety.scene_search`; tests 2
            and 3 are predictions on that scene.
        ours_unit: the unit of our value and of the band where the paper's
            value is words (e.g. "deg" for "about zero"); None for ``unit``.
        measure: ``measure(runs, test)`` gives ours from the runs
            (:class:`Runs`) as ``(value, note)``: a number or a short text,
            and how it was measured. It raises :class:`TestNotRunError` when a test
            it reads was not run, :class:`MeasurementError` when a run lacks
            what it needs.
    """

    key: str
    test: int
    what: str
    paper: float | int | str
    unit: str
    source: str
    quote: str
    band: tuple | None = None
    ours_unit: str | None = None
    measure: Callable[["Runs", int], tuple] | None = dc.field(
        default=None, compare=False, repr=False
    )

    def __post_init__(self):
        if self.band is None:
            return
        arity = {"relative": 2, "absolute": 2, "range": 3, "at_least": 2}
        arity |= {"at_most": 2, "equal": 1}
        kind = self.band[0]
        if kind not in arity or len(self.band) != arity[kind]:
            raise ValueError(f"claim {self.key!r}: bad band {self.band!r}")
        if kind in ("relative", "absolute") and not isinstance(self.paper, int | float):
            raise ValueError(
                f"claim {self.key!r}: a {kind} band needs a number, got {self.paper!r}"
            )


NOT_RUN = "not run"
"""Our value of a claim whose test was not run: neither met nor missed."""


def band_text(band: tuple | None, unit: str = "") -> str:
    """A band in words, e.g. ``+-25 %`` or ``0.35-0.65``."""
    if band is None:
        return "no band"
    kind = band[0]
    u = f" {unit}" if unit else ""
    if kind == "relative":
        return f"+-{band[1] * 100:g} %"
    if kind == "absolute":
        return f"+-{band[1]:g}{u}"
    if kind == "range":
        return f"{band[1]:g}-{band[2]:g}{u}"
    if kind == "at_least":
        return f">= {band[1]:g}{u}"
    if kind == "at_most":
        return f"<= {band[1]:g}{u}"
    return "the same"


def verdict(claim: "Claim", ours) -> tuple[bool | None, str]:
    """Whether ours meets the claim's band, and the verdict in words.

    Returns:
        (met, text): met is None when the claim has no band or ours is
        missing; text says "within +-25 %" or "off: 2.36x the paper's
        (band +-25 %)", and the like.
    """
    band = claim.band
    if band is None:
        return None, "no band: see the note"
    unit = claim.ours_unit or claim.unit
    if ours is None or ours == NOT_RUN:
        return None, f"not measured (band {band_text(band, unit)})"
    if isinstance(ours, str) and band[0] != "equal":
        # The event the band measures did not happen (e.g. no link-5 impact).
        return False, f"off: {ours} (band {band_text(band, unit)})"
    kind = band[0]
    text = band_text(band, unit)
    if kind == "equal":
        met = ours == claim.paper
        return met, "the same" if met else f"differs ({ours} vs {claim.paper})"
    value = float(ours)
    if kind == "relative":
        met = abs(value - claim.paper) <= band[1] * abs(claim.paper)
    elif kind == "absolute":
        met = abs(value - claim.paper) <= band[1]
    elif kind == "range":
        met = band[1] <= value <= band[2]
    elif kind == "at_least":
        met = value >= band[1]
    else:
        met = value <= band[1]
    if met:
        return True, f"within {text}"
    if not isinstance(claim.paper, int | float):
        return False, f"off (band {text})"
    if kind in ("relative", "range", "at_least", "at_most") and claim.paper:
        factor = value / float(claim.paper)
        return False, f"off: {factor:.3g}x the paper's (band {text})"
    delta = value - float(claim.paper)
    return False, f"off by {delta:+.3g} {unit} (band {text})".replace("  ", " ")


class TestNotRunError(LookupError):
    """A test that a claim reads was not run (its value is :data:`NOT_RUN`)."""


class MeasurementError(ValueError):
    """A run that lacks what a claim needs (no metrics, a metric missing)."""


SAME_RUN_TOLERANCE = 1.0e-4
"""Two runs "behave the same" while their joint positions differ by less (rad)."""


@dc.dataclass(frozen=True)
class Runs:
    """The results that the claims are measured on, by scenario name.

    Attributes:
        results: :class:`lwr_safety.results.SimulationResult` objects by
            scenario name (the tests' scenarios are :data:`TEST_SCENARIOS`).
    """

    results: Mapping

    def run(self, test: int):
        """The result of test 1, 2 or 3.

        Raises:
            TestNotRunError: the test's scenario is not among the results.
        """
        result = self.results.get(TEST_SCENARIOS[test])
        if result is None:
            raise TestNotRunError(f"test {test} not run")
        return result

    def metrics(self, test: int) -> Metrics:
        """The metrics of test 1, 2 or 3, every one of them present.

        Raises:
            TestNotRunError: the test was not run.
            MeasurementError: its run has no metrics (it failed), or was
                saved without some of them (by an older version).
        """
        result = self.run(test)
        metrics = result.metrics
        name = result.scenario.name
        if metrics is None:
            raise MeasurementError(
                f"test {test} ('{name}'): the run has no metrics (it failed: "
                f"{result.error})"
            )
        if metrics.missing:
            raise MeasurementError(
                f"test {test} ('{name}'): the run was saved without the metrics "
                f"{', '.join(sorted(metrics.missing))}; run it again"
            )
        return metrics


def _on(metrics: Metrics, link: str) -> list:
    return [i for i in metrics.impacts if link in i.links]


def _only_link_4(metrics: Metrics) -> bool:
    return all(i.links == ("link 4",) for i in metrics.impacts)


def _describe_impacts(metrics: Metrics) -> str:
    impacts = metrics.impacts
    if not impacts:
        return "no impact"
    parts = [
        f"{i.start:.3f}-{i.end:.3f} s on {', '.join(i.links)} ({i.peak_force:.1f} N)"
        for i in impacts
    ]
    return f"{len(impacts)}: " + "; ".join(parts)


def _ratio(a, b):
    if a is None or b is None or b == 0:
        return None
    return a / b


def first_divergence(a, b, tolerance: float = SAME_RUN_TOLERANCE) -> float | None:
    """The first time (s) two runs' joint positions differ by > ``tolerance``."""
    n = min(len(a.logs["time"]), len(b.logs["time"]))
    diff = np.max(np.abs(a.logs["q"][:n] - b.logs["q"][:n]), axis=1)
    hits = np.flatnonzero(diff > tolerance)
    return float(a.logs["time"][hits[0]]) if hits.size else None


def _full_task(runs, test):
    m = runs.metrics(test)
    names = ", ".join(mode.name for mode in m.modes_visited)
    return (
        "no" if m.abort_time is not None else "yes",
        f"modes visited: {names}; final position error "
        f"{m.final_position_error * 1e3:.2f} mm",
    )


def _first_contact(runs, test):
    m = runs.metrics(test)
    if not m.impacts:
        return "no impact", "no impact"
    first = m.impacts[0]
    value = first.start if first.links == ("link 4",) else "not on link 4"
    return value, f"start of the first impact, on {', '.join(first.links)}"


def _major_impacts(metrics: Metrics) -> list:
    low, high = MAJOR_IMPACTS_WINDOW
    return [i for i in _on(metrics, "link 4") if low <= i.start <= high]


def _major_impact_count(runs, test):
    m = runs.metrics(test)
    low, high = MAJOR_IMPACTS_WINDOW
    return (
        len(_major_impacts(m)),
        f"impacts on link 4 starting in {low:g}-{high:g} s; all impacts: "
        f"{_describe_impacts(m)}",
    )


def _major_impacts_window(runs, test):
    major = _major_impacts(runs.metrics(test))
    return (
        f"{major[0].start:.3f}-{major[-1].end:.3f} s" if major else "n/a",
        "first to last contact of the major impacts",
    )


def _peak_force(runs, test):
    m = runs.metrics(test)
    return m.peak_contact_force, f"at t = {m.peak_contact_force_time:.3f} s"


def _contact_speed(runs, test):
    m = runs.metrics(test)
    return (
        m.contact_speed_at_peak_force,
        "speed of the arm's contact point at the peak force; at the start of "
        f"that impact {format_value(m.contact_speed_at_peak_impact, 'm/s', 3, 'n/a')}"
        ", the largest during it "
        f"{format_value(m.max_contact_speed_at_peak_impact, 'm/s', 3, 'n/a')}; "
        "approach (normal) speed at its start "
        f"{format_value(m.approach_speed_at_peak_impact, 'm/s', 3, 'n/a')}",
    )


def _late_link5_impacts(metrics: Metrics) -> list:
    return [i for i in _on(metrics, "link 5") if i.start >= LINK5_WINDOW[0]]


def _link5_impact(runs, test):
    on5 = _late_link5_impacts(runs.metrics(test))
    return (
        on5[0].start if on5 else "none",
        f"start of the first contact involving link 5 after {LINK5_WINDOW[0]:g} s",
    )


def _link5_residual(runs, test):
    r = runs.run(test)
    on5 = _late_link5_impacts(runs.metrics(test))
    if not on5:
        return "no link-5 impact", ""
    time = r.logs["time"]
    window = (time >= on5[0].start) & (time <= on5[-1].end + 0.05)
    peak5 = float(np.max(np.abs(r.logs["residual"][window, 4])))
    return (
        f"peak |r_5| {peak5:.2f} Nm",
        f"r_low,5 = {r.scenario.supervisor.r_low[4]:g} Nm, during the link-5 "
        "contacts + 50 ms",
    )


def _link_4_count(metrics: Metrics):
    """The impacts on link 4 if every impact is on link 4 alone, else why not."""
    return len(_on(metrics, "link 4")) if _only_link_4(metrics) else "not only link 4"


def _test2_impacts(runs, test):
    m = runs.metrics(test)
    where = "only link 4" if _only_link_4(m) else "not only link 4"
    return _link_4_count(m), f"{where}; {_describe_impacts(m)}"


def _test3_impacts(runs, test):
    m = runs.metrics(test)
    return _link_4_count(m), _describe_impacts(m)


def _no_link5(runs, test):
    on5 = _on(runs.metrics(test), "link 5")
    return "none" if not on5 else ", ".join(f"at {i.start:.3f} s" for i in on5), ""


def _peak_orientation_error(runs, test):
    m = runs.metrics(test)
    return (
        m.peak_orientation_geodesic_deg,
        "geodesic angle between the desired and actual orientations; the "
        "largest single roll, pitch or yaw error (the curves of the paper's "
        f"Fig. 7) {m.peak_orientation_angle_deg:.1f} deg",
    )


def _orientation_recovered(runs, test):
    return (
        runs.metrics(test).final_orientation_geodesic_deg,
        "geodesic angle between the desired and actual orientations at the "
        "end of the run",
    )


def _same_as_test2_until(runs, test):
    r = runs.run(test)
    try:
        r2 = runs.run(2)
    except TestNotRunError:
        return NOT_RUN, "test 2 not run"
    t_div = first_divergence(r, r2)
    return (
        t_div if t_div is not None else "never diverges",
        f"first time the joint positions of tests 2 and 3 differ by > "
        f"{SAME_RUN_TOLERANCE:g} rad",
    )


def _abort_where(m: Metrics) -> str:
    k = m.abort_impact
    return f"during impact {k}" if k is not None else "outside any impact"


def _abort_joint(runs, test):
    m = runs.metrics(test)
    if m.abort_time is None:
        return "never aborted", ""
    return (
        m.abort_joint,
        f"r_{m.abort_joint} = {m.abort_residual:.2f} Nm at t = "
        f"{m.abort_time:.3f} s, {_abort_where(m)}",
    )


def _abort_impact(runs, test):
    m = runs.metrics(test)
    if m.abort_time is None:
        return "never aborted", ""
    return (
        m.abort_impact if m.abort_impact is not None else "outside any impact",
        f"abort at t = {m.abort_time:.3f} s; {_describe_impacts(m)}",
    )


def _rest_time(runs, test):
    m = runs.metrics(test)
    return (
        m.rest_time,
        f"every joint speed stays below {REST_SPEED:g} rad/s from then on "
        f"(the absolute criterion; the relative one is the next row); abort at "
        f"{format_value(m.abort_time, 's', 3, 'n/a')}",
    )


def _rest_delay(runs, test):
    m = runs.metrics(test)
    rest = m.rest_time_relative
    return (
        None if rest is None else rest - m.abort_time,
        "from the abort to the time every joint speed stays below "
        f"{REST_FRACTION * 100:g} % of its own post-abort peak"
        + ("" if rest is None else f" (t = {rest:.3f} s)"),
    )


def _position_error_grows(runs, test):
    r = runs.run(test)
    rest = runs.metrics(test).rest_time_relative
    if rest is None:
        return "the arm does not come to rest", ""
    e_p = np.linalg.norm(position_error(r.logs), axis=1)
    e_rest = float(np.interp(rest, r.logs["time"], e_p))
    return (
        "keeps growing" if e_p[-1] > e_rest else "does not grow",
        f"|e_p| {e_rest:.3f} m at rest, {e_p[-1]:.3f} m at the end",
    )


def _gravity_torque(runs, test):
    m = runs.metrics(test)
    if m.final_torque_minus_gravity is None:
        raise MeasurementError(
            f"test {test}: the run has no final_torque_minus_gravity (its logs "
            "have no gravity_torque)"
        )
    return (
        m.final_torque_minus_gravity,
        f"max_i |tau_i - g_i(q)| (Nm) at the end; final joint speed "
        f"{m.final_joint_speed:.2g} rad/s",
    )


def _force_ratio(runs, test):
    m1, m2 = runs.metrics(1), runs.metrics(2)
    return (
        _ratio(m2.peak_contact_force, m1.peak_contact_force),
        "peak contact force of test 2 / test 1",
    )


def _orientation_ratio(runs, test):
    m1, m2 = runs.metrics(1), runs.metrics(2)
    single = _ratio(m2.peak_orientation_angle_deg, m1.peak_orientation_angle_deg)
    return (
        _ratio(m2.peak_orientation_geodesic_deg, m1.peak_orientation_geodesic_deg),
        "geodesic orientation error of test 2 / test 1 (ratio of the largest "
        f"single roll, pitch or yaw errors: {format_value(single, '', 3, 'n/a')})",
    )


def _position_ratio(runs, test):
    m1, m2 = runs.metrics(1), runs.metrics(2)
    return (
        _ratio(m1.peak_position_error, m2.peak_position_error),
        f"peak |e_p|: {m1.peak_position_error * 1e3:.2f} mm (test 1), "
        f"{m2.peak_position_error * 1e3:.2f} mm (test 2)",
    )


def measure(claim: Claim, runs: Runs) -> tuple:
    """Ours of ``claim`` on ``runs``: (value, note).

    Returns:
        The claim's measure, or (:data:`NOT_RUN`, why) when a test it reads
        was not run.

    Raises:
        MeasurementError: the claim has no measure, or a run lacks what it
            needs.
    """
    if claim.measure is None:
        raise MeasurementError(
            f"claim {claim.key!r} of test {claim.test} has no measure"
        )
    try:
        return claim.measure(runs, claim.test)
    except TestNotRunError:
        return NOT_RUN, ""


_S6 = "Sect. VI"

MAJOR_IMPACTS_WINDOW = (0.2, 0.5)
"""Impacts on link 4 that start in this window (s) count as the paper's
"major impacts between t = 0.25 and 0.5 s" (its start less the 0.05 s band
of the first contact)."""

LINK5_WINDOW = (0.6, 0.8)
"""A link-5 impact that starts in this window (s) is the paper's "last
isolated" one "around t = 0.7 s" (its 0.1 s band)."""

CLAIMS = (
    # Test 1: no relaxation, no abort (Figs. 2-5).
    Claim(
        "full_task",
        1,
        "full task executed to the end (never aborted)",
        "yes",
        "",
        f"{_S6}, test 1",
        "no thresholds r_relax and r_abort were imposed and the full task is "
        "executed up to its end",
        band=("equal",),
        measure=_full_task,
    ),
    Claim(
        "first_contact",
        1,
        "first contact on link 4",
        0.25,
        "s",
        f"{_S6}, test 1",
        "three major subsequent impacts on link 4, between t = 0.25 and t = 0.5 s",
        band=("absolute", 0.05),
        measure=_first_contact,
    ),
    Claim(
        "major_impacts",
        1,
        "major impacts on link 4",
        3,
        "",
        f"{_S6}, test 1",
        "there were three major subsequent impacts on link 4",
        band=("equal",),
        measure=_major_impact_count,
    ),
    Claim(
        "major_impacts_window",
        1,
        "time interval of the major impacts",
        "0.25-0.5",
        "s",
        f"{_S6}, test 1",
        "between t = 0.25 and t = 0.5 s",
        measure=_major_impacts_window,
    ),
    Claim(
        "peak_force",
        1,
        "peak contact force",
        55.0,
        "N",
        f"{_S6}, test 1",
        "with a peak collision force of 55 N",
        band=("relative", 0.25),
        measure=_peak_force,
    ),
    Claim(
        "contact_speed",
        1,
        "contact-point speed at the peak impact",
        2.3,
        "m/s",
        f"{_S6}, test 1",
        "and a speed of 2.3 m/s at the contact point",
        band=("relative", 0.25),
        measure=_contact_speed,
    ),
    Claim(
        "link5_impact",
        1,
        "last isolated impact on link 5",
        0.7,
        "s",
        f"{_S6}, test 1",
        "The last isolated impact ... occurs around t = 0.7 s on link 5",
        band=("absolute", 0.1),
        measure=_link5_impact,
    ),
    Claim(
        "link5_residual",
        1,
        "effect of the link-5 impact on r_5",
        "almost unnoticeable",
        "",
        f"{_S6}, test 1; Fig. 4",
        "the effect on residual r_5 is almost unnoticeable",
        measure=_link5_residual,
    ),
    # Test 2: r_relax = 3 Nm (Figs. 6-9).
    Claim(
        "impacts",
        2,
        "impacts, all on link 4",
        3,
        "",
        f"{_S6}, test 2",
        "there were three clear impacts only on link 4",
        band=("equal",),
        measure=_test2_impacts,
    ),
    Claim(
        "peak_force",
        2,
        "peak contact force",
        27.0,
        "N",
        f"{_S6}, test 2",
        "with a halved peak contact force of 27 N",
        band=("relative", 0.25),
        measure=_peak_force,
    ),
    Claim(
        "contact_speed",
        2,
        "contact-point speed at the peak impact",
        1.1,
        "m/s",
        f"{_S6}, test 2",
        "which occurs at a contact speed of 1.1 m/s",
        band=("relative", 0.25),
        measure=_contact_speed,
    ),
    Claim(
        "no_link5",
        2,
        "impact on link 5",
        "none",
        "",
        f"{_S6}, test 2",
        "the collision for link 5 of the previous case no longer occurs",
        band=("equal",),
        measure=_no_link5,
    ),
    Claim(
        "peak_orientation_error",
        2,
        "peak orientation error",
        30.0,
        "deg",
        f"{_S6}, test 2; Fig. 7",
        "reaches a peak of about 30 deg",
        band=("relative", 0.25),
        measure=_peak_orientation_error,
    ),
    Claim(
        "orientation_recovered",
        2,
        "orientation error at the end",
        "about zero",
        "",
        f"{_S6}, test 2; Fig. 7",
        "able to recover approximately zero orientation error before the end "
        "of the trajectory",
        band=("at_most", 1.0),
        ours_unit="deg",
        measure=_orientation_recovered,
    ),
    # Test 3: r_relax = 3 Nm, r_abort = 4 Nm (Figs. 10-12).
    Claim(
        "impacts",
        3,
        "impacts, all on link 4",
        2,
        "",
        f"{_S6}, test 3",
        "Only the first two impacts occur (on link 4)",
        band=("equal",),
        measure=_test3_impacts,
    ),
    Claim(
        "same_as_test2_until",
        3,
        "behaviour identical to test 2 until",
        0.35,
        "s",
        f"{_S6}, test 3",
        "the behavior is exactly the same as in the second case until t = 0.35 s",
        band=("absolute", 0.05),
        measure=_same_as_test2_until,
    ),
    Claim(
        "abort_joint",
        3,
        "joint whose residual exceeds r_abort, at the second impact",
        1,
        "",
        f"{_S6}, test 3",
        "at the second impact the residual r_1 exceeds now r_abort",
        band=("equal",),
        measure=_abort_joint,
    ),
    Claim(
        "abort_impact",
        3,
        "impact during which the task is abandoned",
        2,
        "",
        f"{_S6}, test 3",
        "since at the second impact the residual r_1 exceeds now r_abort",
        band=("equal",),
        measure=_abort_impact,
    ),
    Claim(
        "rest_time",
        3,
        "time at which the robot stops",
        0.44,
        "s",
        f"{_S6}, test 3",
        "stops rather quickly (at t = 0.44 s)",
        measure=_rest_time,
    ),
    Claim(
        "rest_delay",
        3,
        "time from the abort to rest",
        0.09,
        "s",
        f"{_S6}, test 3 (abort near 0.35 s, stop at 0.44 s)",
        "the behavior is exactly the same as in the second case until "
        "t = 0.35 s ... stops rather quickly (at t = 0.44 s)",
        band=("at_most", 0.15),
        measure=_rest_delay,
    ),
    Claim(
        "position_error_grows",
        3,
        "position error after the stop",
        "keeps growing",
        "",
        f"{_S6}, test 3; Fig. 10",
        "The position error in Fig. 10 continues to grow for a while",
        band=("equal",),
        measure=_position_error_grows,
    ),
    Claim(
        "gravity_torque",
        3,
        "steady-state torque",
        "gravity compensation only",
        "",
        f"{_S6}, test 3; Fig. 12",
        "The steady-state torques in Fig. 12 are those provided by gravity "
        "compensation",
        band=("at_most", 0.01),
        ours_unit="Nm",
        measure=_gravity_torque,
    ),
    # Between tests.
    Claim(
        "force_ratio",
        0,
        "peak force, test 2 / test 1",
        0.5,
        "",
        f"{_S6}, test 2",
        "a halved peak contact force (27 N vs 55 N)",
        band=("absolute", 0.15),
        measure=_force_ratio,
    ),
    Claim(
        "orientation_ratio",
        0,
        "peak orientation error, test 2 / test 1",
        5.0,
        "",
        f"{_S6}, test 2; Figs. 3, 7",
        "the orientation error in Fig. 7 grows five time bigger than before",
        band=("range", 3.0, 8.0),
        measure=_orientation_ratio,
    ),
    Claim(
        "position_ratio",
        0,
        "peak position error, test 1 / test 2",
        20.0,
        "",
        f"{_S6}, test 2; Figs. 2, 6",
        "the position error is reduced by a factor of 20",
        band=("at_least", 5.0),
        measure=_position_ratio,
    ),
)
"""Every result the paper reports in Sect. VI."""


def claims(test: int) -> list[Claim]:
    """The paper's claims about one test (1, 2, 3), or between tests (0)."""
    return [c for c in CLAIMS if c.test == test]


def claim(test: int, key: str) -> Claim:
    """One claim, by test number and key."""
    for c in CLAIMS:
        if c.test == test and c.key == key:
            return c
    raise KeyError(f"no claim {key!r} for test {test}")
