# The paper's test 3 (Figs. 10-12): relax above 3 Nm, abandon the task above 4 Nm.
name: task_abort
description: "Test 3: relax above r_relax = 3 Nm, abort above r_abort = 4 Nm (latched)."
supervisor:
  r_relax: 3.0
  r_abort: 4.0
simulator:
  # After the abort the joint damping K_V = 2 K_V0 acts on the wrist's tiny
  # link inertia (about 5e-5 kg m^2 about joint 7): a time constant of about
  # 5 us, which forces an explicit integrator to ~1e-5 s steps (RK3: 58,000
  # steps, 112 s wall). The implicit radau3 takes 1,350 steps (19 s wall).
  integrator: radau3
