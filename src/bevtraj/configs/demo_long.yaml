# `bevtraj demo --config demo_long`: the demo's BEVTraj recipe for twice the optimizer steps (3,400
# of 16 instead of 1,700), for both BEVTraj variants; the MLP and HD-map rows keep their own budgets.
# About 26 minutes on two idle CPU cores instead of 15 (estimated from the demo's phases: a BEVTraj
# step of 16 takes about 0.35-0.4 s there). It shows how far the tiny BEVTraj goes with more steps. The
# same seed gives the same table on the same kind of CPU.
extends: demo
optim:
  schedule_steps: 3400
train:
  max_steps: 3400
