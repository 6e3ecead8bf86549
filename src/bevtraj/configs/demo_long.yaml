# `bevtraj demo --config demo_long`: the demo's BEVTraj recipe for 3x the optimizer steps (1,350 of
# 16 instead of 450), for both BEVTraj variants; the MLP and HD-map rows keep their own budgets.
# About 30 minutes on two idle CPU cores instead of 15 (estimated from the 15-minute run's phases;
# the one measured run took 36 minutes, with the world cached, on a busy machine). It exists
# because the tiny BEVTraj is limited by its training steps at the demo budget, not by its recipe
# (docs/training.md, "Steps, not the recipe"). The same seed gives the same table on the same kind of CPU.
extends: demo
optim:
  schedule_steps: 1350
train:
  max_steps: 1350
