# The paper's test 1 (Figs. 2-5): full task, no relaxation, no abort.
name: no_relaxation
description: "Test 1: full 6-d task kept through the impacts; reflex in the null space only."
supervisor:
  r_relax: null
  r_abort: null
