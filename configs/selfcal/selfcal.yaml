# Observability-aware self-calibration (dissertation ch. 2): small default scale.
# Paper scale: python experiments/selfcal.py --config-name selfcal_paper
# Each group maps onto one library config object (perceptjax.planning.selfcal /
# selfcal_study); override a key as <group>.<key>=value, e.g. problem.horizon=0.05.
defaults:
  - trajectory: default   # SpaceConfig: T, pieces, degree, continuity
  - problem: default      # ProblemConfig: Taylor horizon / order, grids
  - limits: default       # PhysicalLimits
  - solver: default       # SolverConfig: SLSQP budget
  - init: default         # InitConfig: random / PL-random / trace initialisations
  - evaluation: default   # EvaluationConfig: EKF Monte-Carlo runs
  - waypoint: default     # WaypointConfig: Table 2.1 task
  - _self_

seed: 0
compilation_cache: true # persistent XLA cache (~/.cache/perceptjax/jax) for re-runs
progress: true
