# The paper's test 3 (Figs. 10-12): relax above 3 Nm, abandon the task above 4 Nm.
name: task_abort
description: "Test 3: relax above r_relax = 3 Nm, abort above r_abort = 4 Nm (latched)."
supervisor:
  r_relax: 3.0
  r_abort: 4.0
