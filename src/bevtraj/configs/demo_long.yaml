# `bevtraj demo --config demo_long`: the demo's BEVTraj recipe for twice the optimizer steps (2,000
# of 16 instead of 1,000), for both BEVTraj variants; the MLP and HD-map rows keep their own budgets.
# About 22 minutes on two idle CPU cores instead of 13 (estimated from the demo's phases: a BEVTraj
# step of 16 takes about 0.53 s there; the one run took 27 min with the tests beside it). It shows
# how far the tiny BEVTraj goes with more steps (README, "The demo"; docs/training.md, "Steps, not
# the recipe"). The same seed gives the same table on the same kind of CPU.
extends: demo
optim:
  schedule_steps: 2000
train:
  max_steps: 2000
