# Dissertation scale (spec §4.3): 30 initialisations, 10 EKF runs per point, 50 runs
# per representative trajectory, 200 SLSQP iterations, 10 waypoint restarts.
defaults:
  - selfcal
  - _self_

solver:
  maxiter: 200
init:
  num_random_inits: 30
  num_pl_inits: 30
  num_trace_inits: 3
evaluation:
  fig22_runs: 10
  mc_runs: 50
waypoint:
  restarts: 10
  runs: 50
