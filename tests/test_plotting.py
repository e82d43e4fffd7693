"""The paper-style figures, drawn from a short real run with contact."""

import io

import numpy as np
import pytest
from matplotlib.patches import Rectangle

from lwr_safety import apply_overrides, load_scenario, paper, plotting
from lwr_safety.metrics import orientation_error, position_error

pytestmark = pytest.mark.integration

R_ABORT = 100.0  # drawn on the plots, never reached in this run


@pytest.fixture(scope="module")
def result():
    """orientation_relaxation for 0.35 s on the shipped scene.

    The first impact (t = 0.263 s) relaxes the orientation; r_abort =
    R_ABORT is set so that its line is drawn, and never reached.
    """
    from lwr_safety.simulation import simulate

    scenario = apply_overrides(
        load_scenario("orientation_relaxation"),
        ["simulator.duration=0.35", f"supervisor.r_abort={R_ABORT}"],
    )
    r = simulate(scenario)
    # The premises of the tests below.
    assert r.metrics.num_impacts >= 1
    assert len(r.transitions) >= 2
    return r


def visible_axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def lines_with_gid(ax, gid):
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def horizontal_levels(ax, gid):
    levels = []
    for line in lines_with_gid(ax, gid):
        y = np.asarray(line.get_ydata(), dtype=float)
        assert np.ptp(y) == 0.0  # horizontal
        levels.append(float(y[0]))
    return sorted(levels)


def test_residual_figure_has_thresholds_at_the_scenario_values(result):
    sup = result.scenario.supervisor
    fig = plotting.plot_residuals(result)
    axes = visible_axes(fig)
    assert len(axes) == 8  # seven joints and r_CD
    for j, ax in enumerate(axes[:7], start=1):
        assert ax.get_ylabel() == f"$r_{j}$ [Nm]"
        assert horizontal_levels(ax, "r_low") == pytest.approx(
            [-sup.r_low[j - 1], sup.r_low[j - 1]]
        )
        assert horizontal_levels(ax, "r_relax") == pytest.approx([-3.0, 3.0])
        assert horizontal_levels(ax, "r_abort") == pytest.approx([-R_ABORT, R_ABORT])
        # The blue curve is this joint's residual.
        (curve,) = [ln for ln in ax.get_lines() if ln.get_label() == f"$r_{j}$"]
        np.testing.assert_array_equal(
            curve.get_ydata(), result.logs["residual"][:, j - 1]
        )
    last = axes[7]
    assert "[Nm]" in last.get_ylabel()
    assert horizontal_levels(last, "r_relax") == pytest.approx([3.0])
    assert horizontal_levels(last, "r_abort") == pytest.approx([R_ABORT])
    assert all("t [s]" == ax.get_xlabel() for ax in axes[-2:])


def test_residual_figure_shows_what_the_residual_estimates(result):
    """The dashed curve, the plant's tau_K through K_I/(s+K_I), follows r."""
    fig = plotting.plot_residuals(result)
    peak = np.max(np.abs(result.logs["residual"]))
    assert peak > 1.0  # there was a detectable contact
    for j, ax in enumerate(visible_axes(fig)[:7], start=1):
        (truth,) = [ln for ln in ax.get_lines() if "(plant)" in ln.get_label()]
        (curve,) = [ln for ln in ax.get_lines() if ln.get_label() == f"$r_{j}$"]
        error = np.max(np.abs(np.asarray(truth.get_ydata()) - curve.get_ydata()))
        assert error < 0.05 * peak


def test_impacts_are_shaded_and_mode_changes_marked(result):
    fig = plotting.plot_position_errors(result)
    (ax,) = fig.axes
    spans = [p for p in ax.patches if p.get_gid() == "impact"]
    assert len(spans) == result.metrics["num_impacts"]
    for span, impact in zip(spans, result.metrics.impacts, strict=True):
        x = np.asarray(span.get_xy())[:, 0] if not isinstance(span, Rectangle) else None
        if x is None:
            x = np.array([span.get_x(), span.get_x() + span.get_width()])
        assert x.min() == pytest.approx(impact.start)
        assert x.max() >= impact.end - 1e-12
    marks = sorted(float(ln.get_xdata()[0]) for ln in lines_with_gid(ax, "transition"))
    assert marks == pytest.approx(sorted(t.time for t in result.transitions))


def test_position_and_orientation_errors_units_and_data(result):
    fig = plotting.plot_position_errors(result)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "t [s]"
    assert ax.get_ylabel().endswith("[m]")
    curves = [ln for ln in ax.get_lines() if ln.get_label().startswith("$e_")]
    assert len(curves) == 3
    e_p = position_error(result.logs)
    for k, curve in enumerate(curves):
        np.testing.assert_allclose(curve.get_ydata(), e_p[:, k])
    fig = plotting.plot_orientation_errors(result)
    (ax,) = fig.axes
    assert ax.get_ylabel().endswith("[deg]")
    curves = [ln for ln in ax.get_lines() if ln.get_label().startswith("$e_")]
    e_o = orientation_error(result.logs)
    for k, curve in enumerate(curves):
        np.testing.assert_allclose(curve.get_ydata(), np.degrees(e_o[:, k]))
    # Relaxed orientation: the error grew beyond a degree somewhere.
    assert max(np.max(np.abs(c.get_ydata())) for c in curves) > 1.0


def test_torques_of_joints_1_to_3_with_gravity(result):
    fig = plotting.plot_torques(result, joints=(1, 2, 3), gravity=True)
    axes = visible_axes(fig)
    assert len(axes) == 3
    for j, ax in enumerate(axes, start=1):
        assert ax.get_ylabel() == rf"$\tau_{j}$ [Nm]"
        (g,) = lines_with_gid(ax, "gravity")
        (tau,) = [ln for ln in ax.get_lines() if ln.get_label() == rf"$\tau_{j}$"]
        # The curve is the logged g(q) (tested against Pinocchio in
        # test_results); at rest before the motion the controller commands
        # gravity alone: it meets the logged torque.
        np.testing.assert_array_equal(
            g.get_ydata(), result.logs["gravity_torque"][:, j - 1]
        )
        assert g.get_ydata()[0] == pytest.approx(tau.get_ydata()[0], abs=1e-6)
    assert axes[-1].get_xlabel() == "t [s]"


def test_paper_figures_windows_and_captions(result):
    for number in (6, 7, 8, 9):
        spec = paper.figure(number)
        fig = plotting.plot_paper_figure(result, number)
        title = fig.get_suptitle() or fig.axes[0].get_title()
        assert title.startswith(f"Fig. {number}. {spec.caption}")
        if spec.time_window is not None:
            for ax in visible_axes(fig):
                assert ax.get_xlim() == pytest.approx(spec.time_window)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=60)
        assert buffer.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paper_figure_of_another_test_is_refused(result):
    with pytest.raises(ValueError, match="no_relaxation"):
        plotting.plot_paper_figure(result, 2)
    with pytest.raises(KeyError):
        plotting.plot_paper_figure(result, 1)


def test_explanatory_plots(result):
    fig = plotting.plot_contact_force(result)
    (ax,) = fig.axes
    assert ax.get_ylabel() == "contact force [N]"
    (total,) = [ln for ln in ax.get_lines() if "total" in ln.get_label()]
    assert np.max(total.get_ydata()) == pytest.approx(
        result.metrics["peak_contact_force"]
    )
    fig = plotting.plot_residual_vs_contact_torque(result, joints=(1, 2))
    assert len(fig.axes) == 2
    assert all("[Nm]" in ax.get_ylabel() for ax in fig.axes)
    fig = plotting.plot_modes(result)
    ax_r, ax_m = fig.axes
    (step,) = [ln for ln in ax_m.get_lines() if ln.get_gid() is None]
    np.testing.assert_array_equal(step.get_ydata(), result.logs["mode"])
    assert horizontal_levels(ax_r, "r_relax") == pytest.approx([3.0])


def test_residual_figure_draws_the_compared_residual_when_shaped(result):
    """A run whose dynamic threshold shaped the residual: both are drawn."""
    import dataclasses as dc

    logs = dict(result.logs)
    assert "detection_residual" not in logs  # the paper's run: r only
    fig = plotting.plot_residuals(result)
    assert not [
        ln
        for ax in visible_axes(fig)
        for ln in ax.get_lines()
        if "compared" in ln.get_label()
    ]
    logs["detection_residual"] = 0.5 * np.asarray(logs["residual"])
    fig = plotting.plot_residuals(dc.replace(result, logs=logs))
    for j, ax in enumerate(visible_axes(fig)[:7], start=1):
        (line,) = [ln for ln in ax.get_lines() if ln.get_label() == f"$r_{j}$ compared"]
        np.testing.assert_allclose(
            line.get_ydata(), logs["detection_residual"][:, j - 1]
        )
