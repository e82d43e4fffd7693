# The paper's test 2 (Figs. 6-9): orientation relaxed above r_relax = 3 Nm.
name: orientation_relaxation
description: "Test 2: the orientation task is relaxed while r_CD > 3 Nm, then recovered."
supervisor:
  r_relax: 3.0
  r_abort: null
