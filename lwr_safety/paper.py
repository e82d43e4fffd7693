"""The paper's reported numbers and figures, as data, with their provenance.

De Luca and Ferrajoli, "Exploiting Robot Redundancy in Collision Detection
and Reaction", IROS 2008. Every value below is read off the paper (Sect. VI,
"Simulation results", and the captions of Figs. 2-12); the ``source`` of each
says where. Nothing here is computed: these numbers only ever appear *beside*
ours (in ``comparison.md`` written by :mod:`lwr_safety.reproduce`), never in
place of them.

The paper's three tests are the shipped scenarios ``no_relaxation`` (test 1),
``orientation_relaxation`` (test 2) and ``task_abort`` (test 3).
"""

import dataclasses as dc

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
    ),
    Claim(
        "major_impacts_window",
        1,
        "time interval of the major impacts",
        "0.25-0.5",
        "s",
        f"{_S6}, test 1",
        "between t = 0.25 and t = 0.5 s",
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
    ),
    Claim(
        "link5_residual",
        1,
        "effect of the link-5 impact on r_5",
        "almost unnoticeable",
        "",
        f"{_S6}, test 1; Fig. 4",
        "the effect on residual r_5 is almost unnoticeable",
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
    ),
    Claim(
        "rest_time",
        3,
        "time at which the robot stops",
        0.44,
        "s",
        f"{_S6}, test 3",
        "stops rather quickly (at t = 0.44 s)",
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
