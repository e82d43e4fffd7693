"""Plots of one run, laid out like the paper's Figs. 2-12, and of a study.

Every function but :func:`plot_sweep` (the rows of a study) takes a
:class:`~lwr_safety.results.SimulationResult`; each returns a
``matplotlib.figure.Figure`` (made without pyplot, so it works in
scripts, tests and notebooks alike; a notebook shows a returned figure).
Common to all of them:

- the impact intervals (``result.metrics.impacts``: contact force above
  :data:`lwr_safety.metrics.IMPACT_FORCE_THRESHOLD`) are shaded;
- the supervisor's mode is a coloured band along the top of each axes
  (orange REACTING, purple RELAXED, red ABORTED; none while NOMINAL) and each
  mode change (``result.transitions``) a dotted vertical line coloured by the
  mode entered;
- units are SI except angles in deg (as the paper reports them).

The paper's figures are drawn by :func:`plot_paper_figure`; the others
(:func:`plot_contact_force`, :func:`plot_residual_vs_contact_torque`,
:func:`plot_modes`) explain the method in the overview notebook.

Artists that tests look for carry a ``gid``: ``"r_low"``, ``"r_relax"``,
``"r_abort"`` (threshold lines), ``"impact"`` (shaded intervals),
``"transition"`` (mode changes), ``"mode"`` (the mode bands), ``"gravity"``
(g(q) beside the torques), ``"limit"`` (effort limits, drawn when reached).
"""

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from lwr_safety import paper
from lwr_safety.formatting import UNITS, format_value
from lwr_safety.metrics import (
    filtered_contact_torque,
    orientation_error,
    position_error,
)
from lwr_safety.modes import Mode
from lwr_safety.study.specs import ISO_CAVEAT, ISO_TS_15066_UPPER_ARM_ELBOW, _check_list
from lwr_safety.study.tables import _check_rows

MODE_COLORS = {
    Mode.NOMINAL: "0.55",
    Mode.REACTING: "tab:orange",
    Mode.RELAXED: "tab:purple",
    Mode.ABORTED: "tab:red",
    Mode.REFLEX: "tab:brown",
}
"""Colour of each mode: its transition lines and its band on top of the axes."""

IMPACT_COLOR = "0.85"
AXIS_COLORS = ("tab:blue", "tab:green", "k")
"""Colours of the x, y, z (roll, pitch, yaw) curves: none is a mode colour."""
TIME_LABEL = "t [s]"


def _draw_relax_abort_thresholds(ax, sup) -> None:
    """Draws r_relax and r_abort (where the scenario sets them) on ``ax``."""
    for name, value, color, ls in (
        ("relax", sup.r_relax, "tab:purple", "--"),
        ("abort", sup.r_abort, "tab:red", "-."),
    ):
        if value is not None:
            ax.axhline(
                value,
                color=color,
                ls=ls,
                lw=0.9,
                gid=f"r_{name}",
                label=rf"$r_{{{name}}}$ = {value:g} Nm",
            )


def _time(result) -> np.ndarray:
    return np.asarray(result.logs["time"])


def _window_mask(time, window):
    if window is None:
        return np.ones_like(time, dtype=bool)
    return (time >= window[0] - 1e-12) & (time <= window[1] + 1e-12)


def _decorate(ax, result, window=None) -> None:
    """Shades the impacts and marks the mode changes on one axes."""
    for impact in _impacts(result):
        if window is not None and (impact.end < window[0] or impact.start > window[1]):
            continue
        # An impact of one sample is still shown, a logging period wide.
        end = max(impact.end, impact.start + _period(result))
        ax.axvspan(
            impact.start,
            end,
            color=IMPACT_COLOR,
            alpha=0.8,
            lw=0,
            zorder=0,
            gid="impact",
        )
    for transition in result.transitions:
        t = transition.time
        if window is not None and not window[0] <= t <= window[1]:
            continue
        ax.axvline(
            t,
            color=MODE_COLORS[transition.to_mode],
            lw=0.9,
            ls=":",
            zorder=1,
            gid="transition",
        )
    _mode_band(ax, result)
    ax.grid(True, lw=0.3, alpha=0.6)
    if window is not None:
        ax.set_xlim(*window)
    else:
        time = _time(result)
        ax.set_xlim(time[0], time[-1])


def _impacts(result) -> tuple:
    """The run's impacts; none for a failed run without metrics."""
    return () if result.metrics is None else result.metrics.impacts


def _mode_band(ax, result) -> None:
    """A thin band along the top of the axes, coloured by the mode (not NOMINAL)."""
    time = _time(result)
    mode = np.asarray(result.logs["mode"])
    if mode.size == 0:
        return
    changes = np.flatnonzero(np.diff(mode)) + 1
    starts = np.concatenate(([0], changes))
    ends = np.concatenate((changes, [len(mode)]))
    for a, b in zip(starts, ends, strict=True):
        m = Mode(int(mode[a]))
        if m == Mode.NOMINAL:
            continue
        t_end = time[b] if b < len(time) else time[-1]
        ax.axvspan(
            time[a],
            t_end,
            ymin=0.965,
            ymax=1.0,
            color=MODE_COLORS[m],
            lw=0,
            zorder=3,
            gid="mode",
        )


def _period(result) -> float:
    time = _time(result)
    return float(time[1] - time[0]) if len(time) > 1 else 1e-3


def _context_handles(result, window=None) -> list:
    """Legend entries for the contact shading, the mode bands and mode changes."""
    handles = []
    if _impacts(result):
        handles.append(Patch(color=IMPACT_COLOR, label="contact (F > 0.1 N)"))
    visited = sorted({Mode(int(m)) for m in np.unique(result.logs["mode"])})
    for mode in visited:
        if mode != Mode.NOMINAL:
            handles.append(Patch(color=MODE_COLORS[mode], label=f"mode {mode.name}"))
    if result.transitions:
        handles.append(Line2D([], [], color="0.4", lw=0.9, ls=":", label="mode change"))
    return handles


def lines_with_gid(ax, gid: str) -> list:
    """The lines of ``ax`` whose gid is ``gid`` (e.g. "r_low", "transition")."""
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def _title(result, caption: str | None, default: str) -> str:
    name = result.scenario.name
    if caption is None:
        caption = f"{paper.SCENARIO_TITLES.get(name, name)}: {default}"
    return f"{caption}\n(lwr_safety, scenario '{name}')"


def _legend_with_context(ax, result, window, **kwargs) -> None:
    """The axes' own legend entries, then the context ones (contact, modes)."""
    ax.legend(
        handles=ax.get_legend_handles_labels()[0] + _context_handles(result, window),
        fontsize=8,
        **kwargs,
    )


def _plot_task_errors(result, window, caption, errors, labels, ylabel, title):
    """One panel with the three task-error components against time."""
    time = _time(result)
    mask = _window_mask(time, window)
    fig = Figure(figsize=(8.0, 4.2), layout="constrained")
    ax = fig.add_subplot()
    _decorate(ax, result, window)
    for k, label in enumerate(labels):
        ax.plot(time[mask], errors[mask, k], color=AXIS_COLORS[k], lw=1.2, label=label)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel(ylabel)
    ax.set_title(_title(result, caption, title), fontsize=10)
    _legend_with_context(ax, result, window, loc="best")
    return fig


def plot_position_errors(result, window=None, caption=None) -> Figure:
    """The position errors e_p = p_d - p (m) on x, y, z (Figs. 2, 6, 10)."""
    return _plot_task_errors(
        result,
        window,
        caption,
        position_error(result.logs),
        [f"$e_{axis}$" for axis in "xyz"],
        "position error [m]",
        "Position errors",
    )


def plot_orientation_errors(result, window=None, caption=None) -> Figure:
    """The Euler-angle errors (deg), roll, pitch, yaw (Figs. 3, 7)."""
    return _plot_task_errors(
        result,
        window,
        caption,
        np.degrees(orientation_error(result.logs)),
        [f"$e_{{\\mathrm{{{angle}}}}}$" for angle in ("roll", "pitch", "yaw")],
        "orientation error (RPY angles) [deg]",
        "Orientation errors",
    )


def _joint_grid(num_joints: int, extra_panel: bool):
    """A figure with one axes per joint (two columns) and maybe one more.

    The lowest visible axes of each column carries the time label and ticks.
    """
    panels = num_joints + (1 if extra_panel else 0)
    cols = 1 if panels <= 3 else 2
    rows = int(np.ceil(panels / cols))
    fig = Figure(
        figsize=(10.0 if cols == 2 else 8.0, 1.9 * rows + 1.0), layout="constrained"
    )
    grid = fig.subplots(rows, cols, sharex=True, squeeze=False)
    axes = grid.ravel()
    for ax in axes[panels:]:
        ax.set_visible(False)
    for k in range(panels):
        row, col = divmod(k, cols)
        below = (row + 1) * cols + col
        if below >= panels:
            grid[row, col].xaxis.set_tick_params(labelbottom=True)
            grid[row, col].set_xlabel(TIME_LABEL)
    return fig, axes[:panels]


def _threshold_lines(ax, value, gid, style, label) -> None:
    for sign in (1.0, -1.0):
        ax.axhline(
            sign * value,
            color=style[0],
            ls=style[1],
            lw=0.9,
            gid=gid,
            label=label if sign > 0 else None,
            zorder=2,
        )


def plot_residuals(
    result, joints=None, window=None, caption=None, contact_torque=True
) -> Figure:
    """The residuals r_i (Nm) with the thresholds (Figs. 4, 8, 11).

    One panel per joint with +-r_low,i (eq. (23)) and, when the scenario sets
    them, +-r_relax and +-r_abort (eqs. (25), (26); they apply to
    r_CD = max_i |r_i|, so they are drawn on every panel). A last panel shows
    r_CD itself against r_relax and r_abort. When the run's dynamic
    threshold shaped the residual the supervisor compares (its
    ``detection_residual`` log), that residual is drawn too (orange); r_CD,
    the supervisor's, is then that residual's.

    Args:
        result: the run.
        joints: the 1-based joints to plot (default all).
        window: the time interval (s) shown, or None for the whole run.
        caption: the title; default the paper's wording.
        contact_torque: also draw the plant's true contact torque tau_K
            filtered by K_I / (s + K_I) (what the residual estimates, eq. (8)),
            as a thin dashed line.
    """
    joints = tuple(range(1, 8)) if joints is None else tuple(joints)
    time = _time(result)
    mask = _window_mask(time, window)
    residual = np.asarray(result.logs["residual"])
    # The residual the supervisor compared, when the dynamic threshold
    # shaped it (compensated, low-passed).
    compared = result.logs.get("detection_residual")
    sup = result.scenario.supervisor
    truth = None
    if contact_torque:
        truth = filtered_contact_torque(
            time, np.asarray(result.logs["tau_contact"]), result.scenario.observer.K_I
        )
    fig, axes = _joint_grid(len(joints), extra_panel=True)
    for ax, j in zip(axes, joints, strict=False):
        _decorate(ax, result, window)
        ax.plot(
            time[mask],
            residual[mask, j - 1],
            color="tab:blue",
            lw=1.2,
            label=f"$r_{j}$",
        )
        if compared is not None:
            ax.plot(
                time[mask],
                np.asarray(compared)[mask, j - 1],
                color="tab:orange",
                lw=0.9,
                label=f"$r_{j}$ compared",
            )
        if truth is not None:
            ax.plot(
                time[mask],
                truth[mask, j - 1],
                color="k",
                lw=0.7,
                ls="--",
                label=r"$K_I/(s+K_I)\,\tau_{K}$ (plant)",
            )
        _threshold_lines(
            ax,
            sup.r_low[j - 1],
            "r_low",
            ("tab:green", ":"),
            f"$r_{{low,{j}}}$ = {sup.r_low[j - 1]:g} Nm",
        )
        if sup.r_relax is not None:
            _threshold_lines(
                ax,
                sup.r_relax,
                "r_relax",
                ("tab:purple", "--"),
                rf"$r_{{relax}}$ = {sup.r_relax:g} Nm",
            )
        if sup.r_abort is not None:
            _threshold_lines(
                ax,
                sup.r_abort,
                "r_abort",
                ("tab:red", "-."),
                rf"$r_{{abort}}$ = {sup.r_abort:g} Nm",
            )
        ax.set_ylabel(f"$r_{j}$ [Nm]")
        _autoscale_to_signal(ax, residual[mask, j - 1], sup.r_low[j - 1])
    # The last panel: r_CD = max_i |r_i| against the relax/abort thresholds.
    ax = axes[-1]
    _decorate(ax, result, window)
    r_cd = np.asarray(result.logs["residual_max"])
    ax.plot(
        time[mask],
        r_cd[mask],
        color="tab:blue",
        lw=1.2,
        label=r"$r_{CD} = \max_i |r_i|$",
    )
    _draw_relax_abort_thresholds(ax, sup)
    ax.set_ylabel(r"$r_{CD}$ [Nm]")
    ax.set_ylim(bottom=0.0)
    handles = [
        Line2D([], [], color="tab:blue", lw=1.2, label=r"residual $r_i$"),
    ]
    if truth is not None:
        handles.append(
            Line2D(
                [],
                [],
                color="k",
                lw=0.7,
                ls="--",
                label=r"$K_I/(s+K_I)\,\tau_K$ (the plant's contact torque)",
            )
        )
    handles.append(
        Line2D([], [], color="tab:green", ls=":", label=r"$\pm r_{low,i}$ (detection)")
    )
    if sup.r_relax is not None:
        handles.append(
            Line2D(
                [],
                [],
                color="tab:purple",
                ls="--",
                label=rf"$\pm r_{{relax}}$ = {sup.r_relax:g} Nm",
            )
        )
    if sup.r_abort is not None:
        handles.append(
            Line2D(
                [],
                [],
                color="tab:red",
                ls="-.",
                label=rf"$\pm r_{{abort}}$ = {sup.r_abort:g} Nm",
            )
        )
    handles += _context_handles(result, window)
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=8)
    fig.suptitle(_title(result, caption, "Residuals"), fontsize=10)
    return fig


def _autoscale_to_signal(ax, signal, floor) -> None:
    """Y limits that show the signal and at least the detection threshold."""
    peak = max(float(np.max(np.abs(signal))) if signal.size else 0.0, 1.5 * floor)
    ax.set_ylim(-1.1 * peak, 1.1 * peak)


def plot_torques(
    result, joints=None, window=None, caption=None, gravity=None
) -> Figure:
    """The commanded (saturated) control torques tau_i (Nm) (Figs. 5, 9, 12).

    Args:
        result: the run.
        joints: the 1-based joints to plot (default all; Fig. 12: 1-3).
        window: the time interval (s) shown, or None for the whole run.
        caption: the title; default the paper's wording.
        gravity: also draw the gravity torque g(q) (dashed, the logged
            ``gravity_torque``), to compare with the steady torque after an
            abort; default: when the run aborted.
    """
    joints = tuple(range(1, 8)) if joints is None else tuple(joints)
    time = _time(result)
    mask = _window_mask(time, window)
    tau = np.asarray(result.logs["tau"])
    if gravity is None:
        gravity = result.metrics is not None and result.metrics.abort_time is not None
    g = np.asarray(result.logs["gravity_torque"]) if gravity else None
    limits = result.scenario.robot.effort_limits
    fig, axes = _joint_grid(len(joints), extra_panel=False)
    for ax, j in zip(axes, joints, strict=False):
        _decorate(ax, result, window)
        ax.plot(
            time[mask], tau[mask, j - 1], color="tab:blue", lw=1.2, label=rf"$\tau_{j}$"
        )
        if g is not None:
            ax.plot(
                time[mask],
                g[mask, j - 1],
                color="k",
                lw=0.8,
                ls="--",
                gid="gravity",
                label=f"$g_{j}(q)$",
            )
        ax.set_ylabel(rf"$\tau_{j}$ [Nm]")
        peak = float(np.max(np.abs(tau[mask, j - 1])))
        if peak >= 0.9 * limits[j - 1]:
            for sign in (1.0, -1.0):
                ax.axhline(
                    sign * limits[j - 1], color="0.4", lw=0.7, ls=":", gid="limit"
                )
    handles = [
        Line2D([], [], color="tab:blue", lw=1.2, label=r"commanded torque $\tau_i$")
    ]
    if g is not None:
        handles.append(
            Line2D([], [], color="k", lw=0.8, ls="--", label=r"gravity $g_i(q)$")
        )
    handles += _context_handles(result, window)
    if any(lines_with_gid(ax, "limit") for ax in axes):
        handles.append(
            Line2D([], [], color="0.4", lw=0.7, ls=":", label="effort limit")
        )
    ncol = 4 if len(axes) > 3 else 3
    fig.legend(handles=handles, loc="outside lower center", ncol=ncol, fontsize=8)
    fig.suptitle(_title(result, caption, "Control torques"), fontsize=10)
    return fig


_PLOTTERS = {
    "position_errors": plot_position_errors,
    "orientation_errors": plot_orientation_errors,
    "residuals": plot_residuals,
    "torques": plot_torques,
}


def plot_paper_figure(result, number: int) -> Figure:
    """The paper's figure ``number`` (2-12) drawn from our ``result``.

    Raises:
        KeyError: no such figure.
        ValueError: the result is not of the figure's scenario.
    """
    fig_spec = paper.figure(number)
    if result.scenario.name != fig_spec.scenario:
        raise ValueError(
            f"Fig. {number} belongs to scenario {fig_spec.scenario!r}, "
            f"not {result.scenario.name!r}"
        )
    caption = f"Fig. {number}. {fig_spec.caption}"
    plotter = _PLOTTERS[fig_spec.quantity]
    kwargs = {"window": fig_spec.time_window, "caption": caption}
    if fig_spec.quantity in ("residuals", "torques"):
        kwargs["joints"] = fig_spec.joints
    return plotter(result, **kwargs)


def plot_contact_force(result, window=None) -> Figure:
    """The contact force on the arm (N) per body, with the impacts shaded."""
    time = _time(result)
    mask = _window_mask(time, window)
    fig = Figure(figsize=(8.0, 3.8), layout="constrained")
    ax = fig.add_subplot()
    _decorate(ax, result, window)
    ax.plot(
        time[mask],
        result.logs["contact_force"][mask],
        color="k",
        lw=1.4,
        label=r"$|F|$ total",
    )
    per_link = np.asarray(result.logs["contact_force_links"])
    for i in range(per_link.shape[1]):
        if np.any(per_link[mask, i] > 0.1):
            label = "base" if i == 0 else f"link {i}"
            ax.plot(time[mask], per_link[mask, i], lw=1.0, ls="--", label=label)
    ax.set_xlabel(TIME_LABEL)
    ax.set_ylabel("contact force [N]")
    ax.set_title(
        f"Contact force on the arm (scenario '{result.scenario.name}')", fontsize=10
    )
    _legend_with_context(ax, result, window)
    return fig


def plot_residual_vs_contact_torque(result, joints=(1, 2, 4), window=None) -> Figure:
    """The residual r beside tau_K and K_I/(s + K_I) tau_K, per joint.

    Eq. (8): each r_i is tau_K,i filtered by a unit-gain first-order lag of
    time constant 1/K_I. The plant's generalized contact force tau_K (the
    ground truth) is drawn raw (thin grey) and filtered (dashed black).
    """
    joints = tuple(joints)
    time = _time(result)
    mask = _window_mask(time, window)
    tau_K = np.asarray(result.logs["tau_contact"])
    filtered = filtered_contact_torque(time, tau_K, result.scenario.observer.K_I)
    residual = np.asarray(result.logs["residual"])
    fig = Figure(figsize=(8.0, 2.2 * len(joints) + 0.8), layout="constrained")
    axes = fig.subplots(len(joints), 1, sharex=True, squeeze=False).ravel()
    for ax, j in zip(axes, joints, strict=True):
        _decorate(ax, result, window)
        ax.plot(
            time[mask],
            tau_K[mask, j - 1],
            color="0.55",
            lw=0.8,
            label=r"$\tau_K$ (plant)",
        )
        ax.plot(
            time[mask],
            filtered[mask, j - 1],
            color="k",
            lw=1.0,
            ls="--",
            label=r"$K_I/(s+K_I)\,\tau_K$",
        )
        ax.plot(
            time[mask],
            residual[mask, j - 1],
            color="tab:blue",
            lw=1.2,
            label="$r$ (observer)",
        )
        ax.set_ylabel(f"joint {j} [Nm]")
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel(TIME_LABEL)
    fig.suptitle(
        "The residual estimates the filtered contact torque "
        f"(scenario '{result.scenario.name}')",
        fontsize=10,
    )
    return fig


def plot_modes(result, window=None) -> Figure:
    """The supervisor's mode over time, with r_CD and its thresholds."""
    time = _time(result)
    mask = _window_mask(time, window)
    fig = Figure(figsize=(8.0, 4.6), layout="constrained")
    ax_r, ax_m = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1))
    sup = result.scenario.supervisor
    _decorate(ax_r, result, window)
    ax_r.plot(
        time[mask],
        result.logs["residual_max"][mask],
        color="tab:blue",
        lw=1.2,
        label=r"$r_{CD} = \max_i |r_i|$",
    )
    ax_r.plot(
        time[mask],
        result.logs["collision_index"][mask],
        color="tab:gray",
        lw=0.9,
        label=r"$CD = \max_i |r_i| / r_{low,i}$",
    )
    ax_r.axhline(
        1.0,
        color="tab:green",
        ls=":",
        lw=0.9,
        gid="r_low",
        label="$CD$ = 1 (detection)",
    )
    _draw_relax_abort_thresholds(ax_r, sup)
    ax_r.set_ylabel(r"$r_{CD}$ [Nm], $CD$ [-]")
    ax_r.legend(fontsize=8)
    _decorate(ax_m, result, window)
    ax_m.step(time[mask], result.logs["mode"][mask], where="post", color="k", lw=1.2)
    ax_m.set_yticks([int(m) for m in Mode], [m.name for m in Mode], fontsize=8)
    ax_m.set_ylim(-0.5, max(Mode) + 0.5)
    ax_m.set_ylabel("mode")
    ax_m.set_xlabel(TIME_LABEL)
    fig.suptitle(f"Supervisor (scenario '{result.scenario.name}')", fontsize=10)
    return fig


def estimate_aligned(result) -> dict:
    """The contact estimator's logs aligned with the inputs they came from.

    The estimate logged at sample i + 1 was computed from the state and the
    residual at sample i (loggers publish before the estimator's update):
    row i of each returned array is that estimate (the last row repeats).

    Returns:
        ``link``, ``point`` (N x 3, m), ``force`` (N x 3, N), ``ambiguous``.

    Raises:
        KeyError: the run had no estimator (``estimator.enabled = false``).
    """
    logs = result.logs
    if "contact_link_estimate" not in logs:
        raise KeyError(
            "the result has no contact estimate (run with estimator.enabled = true)"
        )

    def shift(a):
        a = np.asarray(a)
        return np.concatenate([a[1:], a[-1:]])

    return {
        "link": shift(logs["contact_link_estimate"]),
        "point": shift(logs["contact_point_estimate"]),
        "force": shift(logs["contact_force_estimate"]),
        "ambiguous": shift(logs["contact_estimate_ambiguous"]),
    }


def plot_contact_estimate(result, window=None) -> Figure:
    """The estimated contact force against the plant's, over time.

    Three panels: the force magnitude (the plant's total contact force on
    the arm and the estimate), the angle between the two forces (deg), and
    the contact link (the plant's, with the largest force, and the
    estimate's; ambiguous estimates hollow). Each estimate is drawn at the
    time of the inputs it was computed from (:func:`estimate_aligned`).
    """
    time = _time(result)
    mask = _window_mask(time, window)
    estimate = estimate_aligned(result)
    logs = result.logs
    f_true = np.asarray(logs["contact_force_vector"])
    f_est = estimate["force"]
    mag_true = np.linalg.norm(f_true, axis=1)
    mag_est = np.linalg.norm(f_est, axis=1)
    both = (mag_true > 0.1) & (mag_est > 0)
    cosine = np.einsum("ij,ij->i", f_true, f_est) / np.where(
        both, mag_true * mag_est, 1.0
    )
    angle = np.where(both, np.degrees(np.arccos(np.clip(cosine, -1, 1))), np.nan)
    fig = Figure(figsize=(8.0, 6.4), layout="constrained")
    ax_f, ax_a, ax_l = fig.subplots(3, 1, sharex=True, height_ratios=(2, 1.3, 1))
    for ax in (ax_f, ax_a, ax_l):
        _decorate(ax, result, window)
    ax_f.plot(time[mask], mag_true[mask], color="k", lw=1.4, label="plant $|F|$")
    ax_f.plot(
        time[mask], mag_est[mask], color="tab:red", lw=1.0, ls="--", label="estimate"
    )
    ax_f.set_ylabel("contact force [N]")
    ax_f.legend(fontsize=8)
    ax_a.plot(time[mask], angle[mask], color="tab:blue", lw=1.0)
    ax_a.set_ylabel("direction error [deg]")
    true_link = np.where(
        mag_true > 0.1, np.argmax(logs["contact_force_links"], axis=1), np.nan
    )
    link = np.where(estimate["link"] > 0, estimate["link"], np.nan).astype(float)
    ambiguous = np.asarray(estimate["ambiguous"], dtype=bool)
    ax_l.plot(time[mask], true_link[mask], color="k", lw=3, alpha=0.4, label="plant")
    sure = mask & ~ambiguous
    ax_l.plot(time[sure], link[sure], "o", color="tab:red", ms=2.5, label="estimate")
    unsure = mask & ambiguous
    ax_l.plot(
        time[unsure],
        link[unsure],
        "o",
        mfc="none",
        color="tab:red",
        ms=3.5,
        label="estimate, ambiguous",
    )
    ax_l.set_ylim(0.5, 7.5)
    ax_l.set_yticks(range(1, 8))
    ax_l.set_ylabel("link")
    ax_l.set_xlabel(TIME_LABEL)
    ax_l.legend(fontsize=7, ncol=3)
    fig.suptitle(
        f"Contact estimate against the plant (scenario '{result.scenario.name}')",
        fontsize=10,
    )
    return fig


# ---------------------------------------------------------------- studies

DEFAULT_PLOT_KEYS = (
    "peak_contact_force",
    "peak_position_error",
    "peak_orientation_geodesic_deg",
    "final_position_error",
)
"""The metrics :func:`plot_sweep` draws when none are given."""

_FORCE_KEYS = ("peak_contact_force",)


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _numeric(values) -> bool:
    return all(
        _is_number(v) and math.isfinite(v) for v in values if v is not None
    ) and any(v is not None for v in values)


def _label(key: str) -> str:
    unit = UNITS.get(key)
    return f"{key} [{unit}]" if unit else key


def plot_sweep(
    rows: Sequence[dict], x_key: str = "value", y_keys: Sequence[str] | None = None
) -> Figure:
    """One panel per metric against the swept value (or the strategy).

    A numeric x gives lines with markers; any other x (strategy names, null
    or list values) gives one labelled position per row. Force panels
    (``peak_contact_force``) carry the ISO/TS 15066 upper arm / elbow limits
    as horizontal lines (``gid`` ``"iso_transient"`` and
    ``"iso_quasi_static"``), with the caveat of
    :data:`ISO_TS_15066_UPPER_ARM_ELBOW` in their legend. Rows where a metric
    is None are left out of that panel.

    Args:
        rows: rows from :func:`lwr_safety.study.sweep` or
            :func:`lwr_safety.study.compare_strategies`.
        x_key: the row key on the x axis.
        y_keys: the row keys to plot; :data:`DEFAULT_PLOT_KEYS` if None.

    Returns:
        A matplotlib Figure (made without pyplot).
    """
    rows = _check_rows(rows)
    if not rows:
        raise ValueError("plot_sweep: no rows")
    if y_keys is None:
        y_keys = list(DEFAULT_PLOT_KEYS)
    y_keys = _check_list(y_keys, "y_keys", "row keys")
    known = set().union(*(row.keys() for row in rows))
    for argument, keys in (("x_key", [x_key]), ("y_keys", y_keys)):
        unknown = [k for k in keys if k not in known]
        if unknown:
            raise ValueError(
                f"plot_sweep: {argument} {unknown[0]!r} is not a row key; the "
                f"rows have: {', '.join(sorted(map(str, known)))}"
            )
    if not y_keys:
        raise ValueError("plot_sweep: y_keys is empty")
    xs = [row.get(x_key) for row in rows]
    numeric = _numeric(xs)
    if numeric:
        positions = [float(x) if x is not None else None for x in xs]
    else:
        positions = list(range(len(rows)))
    fig = Figure(figsize=(7.0, 1.9 * len(y_keys) + 1.0), layout="constrained")
    axes = fig.subplots(len(y_keys), 1, sharex=True, squeeze=False)[:, 0]
    for ax, key in zip(axes, y_keys, strict=True):
        pts = [
            (p, row.get(key))
            for p, row in zip(positions, rows, strict=True)
            if p is not None and _is_number(row.get(key))
        ]
        if pts:
            px, py = zip(*pts, strict=True)
            ax.plot(px, py, "o-" if numeric else "o", color="tab:blue", gid="metric")
        if key in _FORCE_KEYS:
            limits = ISO_TS_15066_UPPER_ARM_ELBOW
            ax.axhline(
                limits["transient_force"],
                color="tab:red",
                ls="--",
                gid="iso_transient",
                label=f"transient {limits['transient_force']:.0f} N",
            )
            ax.axhline(
                limits["quasi_static_force"],
                color="tab:orange",
                ls=":",
                gid="iso_quasi_static",
                label=f"quasi-static {limits['quasi_static_force']:.0f} N",
            )
            ax.set_ylim(bottom=0.0)
            ax.legend(
                title="ISO/TS 15066 upper arm/elbow",
                fontsize="x-small",
                title_fontsize="x-small",
                loc="best",
            )
        ax.set_ylabel(_label(key), fontsize="small")
        ax.grid(True, alpha=0.3)
    if not numeric:
        axes[-1].set_xticks(
            positions,
            [format_value(x, separator=",", brackets=False) for x in xs],
            rotation=15,
        )
    field = rows[0].get("field", x_key) if x_key == "value" else x_key
    axes[-1].set_xlabel(field)
    scenario = rows[0].get("scenario", "")
    title = (
        "reaction strategies on one geometry"
        if field == "strategy"
        else f"{scenario}: sweep of {field}"
    )
    if any(k in _FORCE_KEYS for k in y_keys):
        title += "\n" + ISO_CAVEAT
    fig.suptitle(title, fontsize="small")
    return fig
