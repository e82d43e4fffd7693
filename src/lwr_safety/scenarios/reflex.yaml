# The baseline the paper improves on (Sect. III, eq. (9), from its ref. [16]):
# on the first detection the task is abandoned for tau = g + K_R r.
name: reflex
description: "Baseline: on the first detection (CD > 1), abandon the task for tau = g + K_R r."
supervisor:
  strategy: reflex
