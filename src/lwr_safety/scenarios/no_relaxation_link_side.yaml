# The paper's test 1 on the link-side rigid-body model alone: no reflected
# actuator inertia in M(q) (the paper's M(q) includes them; see models/README.md).
name: no_relaxation_link_side
description: "Test 1 without reflected actuator inertias: the link-side rigid-body model alone."
robot:
  reflected_inertia: [0, 0, 0, 0, 0, 0, 0]
supervisor:
  r_relax: null
  r_abort: null
