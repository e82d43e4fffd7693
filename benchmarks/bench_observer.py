"""Cost of C^T(q, qd) qd and of one MomentumObserver derivative evaluation.

Prints, measured in one run on the LWR model (n = 7), the time of one
evaluation of

- C^T qd: the fast exact route (lwr_safety.dynamics.coriolis_transpose_times_v,
  the kinetic-energy-gradient / modified Newton-Euler pass on Drake's poses)
  with its two backends (the compiled kernel, the default, and numpy), the
  direct baseline (AutoDiff of M(q) along qd, the reference route), the
  AutoDiff gradient of the kinetic energy (n derivative directions), and
  Pinocchio's computeCoriolisMatrix(...).T @ v (C++, an external reference);
- one call of the compiled model of the whole arm
  (lwr_safety.dynamics.ArmDynamics: M, g, C qd, C^T qd, X_WE, J, Jdot qd)
  and of its observer and controller terms;
- one observer derivative (EvalTimeDerivatives on fresh state input, so the
  cached dynamic terms are recomputed) on the compiled backend (one kernel
  call per state), and on the drake backend with the fast route, the
  AutoDiff baseline and Pinocchio's C^T qd;

as ratios. Each figure is the best of several repeats (the machine is shared).

    python benchmarks/bench_observer.py
"""

from pathlib import Path

import numpy as np
import pinocchio as pin
from bench_closed_loop import best_time
from pydrake.autodiffutils import InitializeAutoDiff

from lwr_safety import dynamics
from lwr_safety.plant import arm_model_path, make_arm_plant
from lwr_safety.systems.momentum_observer import MomentumObserver


def main():
    plant = make_arm_plant()
    n = plant.num_velocities()
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)

    model = pin.buildModelFromXML(Path(arm_model_path()).read_text())
    data = model.createData()

    ad_plant = plant.ToAutoDiffXd()
    ad_context = ad_plant.CreateDefaultContext()

    def kinetic_energy_gradient():
        ad_plant.SetPositions(ad_context, InitializeAutoDiff(q))
        ad_plant.SetVelocities(ad_context, InitializeAutoDiff(v, np.zeros((n, n))))
        return ad_plant.CalcKineticEnergy(ad_context).derivatives()

    # Same numbers, all routes.
    fast = dynamics.coriolis_transpose_times_v(plant, context)
    assert dynamics.coriolis_transpose_evaluator(plant).backend == "compiled"
    numpy_route = dynamics.CoriolisTransposeTimesV(plant, backend="numpy")
    reference = pin.computeCoriolisMatrix(model, data, q, v).T @ v
    for other in (
        numpy_route(context),
        dynamics.coriolis_transpose_times_v_autodiff(plant, context),
        kinetic_energy_gradient(),
        dynamics.coriolis_matrix_christoffel(plant, context).T @ v,
        reference,
    ):
        assert np.linalg.norm(fast - other) <= 1e-9 * np.linalg.norm(reference)

    times = {
        "fast (dynamics.coriolis_transpose_times_v)": best_time(
            lambda: dynamics.coriolis_transpose_times_v(plant, context), 2000
        ),
        "fast, numpy backend": best_time(lambda: numpy_route(context), 2000),
        "AutoDiff of M(q) along qd (direct baseline)": best_time(
            lambda: dynamics.coriolis_transpose_times_v_autodiff(plant, context), 200
        ),
        "AutoDiff gradient of T (n directions)": best_time(
            kinetic_energy_gradient, 200
        ),
        "explicit C (Christoffel, AutoDiff dM/dq)": best_time(
            lambda: dynamics.coriolis_matrix_christoffel(plant, context).T @ v, 200
        ),
        "Pinocchio computeCoriolisMatrix(...).T @ v": best_time(
            lambda: pin.computeCoriolisMatrix(model, data, q, v).T @ v, 2000
        ),
    }
    arm = dynamics.ArmDynamics(plant, plant.GetBodyByName("lwr_link_7").body_frame())
    kernel = arm.kernel
    times["ArmDynamics.calc (everything, compiled)"] = best_time(
        lambda: arm.calc(q, v), 2000
    )
    times["ArmDynamics kernel.observer_terms"] = best_time(
        lambda: kernel.observer_terms(q, v), 2000
    )
    times["ArmDynamics kernel.controller_terms (6 rows)"] = best_time(
        lambda: kernel.controller_terms(q, v, 6, 1e-6), 2000
    )
    baseline = times["AutoDiff of M(q) along qd (direct baseline)"]
    print(f"C^T(q, qd) qd on the LWR (n = {n}), one evaluation:")
    for name, seconds in times.items():
        print(
            f"  {name:46s} {seconds * 1e6:8.1f} us   baseline/this = "
            f"{baseline / seconds:6.1f}"
        )
    pin_time = times["Pinocchio computeCoriolisMatrix(...).T @ v"]
    print(
        f"  fast / Pinocchio = "
        f"{times['fast (dynamics.coriolis_transpose_times_v)'] / pin_time:.1f}"
    )

    # One observer derivative: alternate two state inputs so that every
    # evaluation recomputes the cached terms (M, C^T qd, force elements).
    def observer_cost(observer, number):
        observer_context = observer.CreateDefaultContext()
        states = [np.r_[q, v], np.r_[q + 0.1, v - 0.1]]
        port = observer.get_state_input_port()
        observer.get_actuation_input_port().FixValue(observer_context, np.zeros(n))
        counter = [0]

        def evaluate():
            counter[0] ^= 1
            port.FixValue(observer_context, states[counter[0]])
            return observer.EvalTimeDerivatives(observer_context)

        def fix_only():
            counter[0] ^= 1
            port.FixValue(observer_context, states[counter[0]])

        return best_time(evaluate, number), best_time(fix_only, number)

    compiled_observer = MomentumObserver(make_arm_plant(), 100.0, backend="compiled")
    fast_observer = MomentumObserver(make_arm_plant(), 100.0, backend="drake")
    slow_plant = make_arm_plant()
    slow_observer = MomentumObserver(slow_plant, 100.0, backend="drake")
    # The same system with the AutoDiff baseline for C^T qd.
    slow_observer._coriolis_transpose = lambda context, v_: (
        dynamics.coriolis_transpose_times_v_autodiff(slow_plant, context)
    )
    # And with Pinocchio's C^T qd (C++ throughout) as the external reference.
    pin_observer = MomentumObserver(make_arm_plant(), 100.0, backend="drake")
    pin_observer._coriolis_transpose = lambda context, v_: (
        pin.computeCoriolisMatrix(model, data, q, v_).T @ v_
    )
    compiled_eval, _ = observer_cost(compiled_observer, 1000)
    fast_eval, fix_cost = observer_cost(fast_observer, 1000)
    slow_eval, _ = observer_cost(slow_observer, 200)
    pin_eval, _ = observer_cost(pin_observer, 1000)
    print("MomentumObserver, one EvalTimeDerivatives on a new state input:")
    print(f"  compiled backend            {compiled_eval * 1e6:8.1f} us")
    print("  drake backend:")
    print(f"  with the fast C^T qd        {fast_eval * 1e6:8.1f} us")
    print(f"  with the AutoDiff baseline  {slow_eval * 1e6:8.1f} us")
    print(f"  with Pinocchio's C^T qd     {pin_eval * 1e6:8.1f} us")
    print(f"  (setting the input alone    {fix_cost * 1e6:8.1f} us)")
    print(f"  drake/compiled = {fast_eval / compiled_eval:.2f}")
    print(f"  baseline/fast = {slow_eval / fast_eval:.1f}")
    print(f"  fast/Pinocchio = {fast_eval / pin_eval:.2f}")
    print(
        f"  fast C^T qd share of the fast derivative = "
        f"{times['fast (dynamics.coriolis_transpose_times_v)'] / fast_eval:.0%}"
    )


if __name__ == "__main__":
    main()
