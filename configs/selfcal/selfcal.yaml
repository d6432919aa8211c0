# Observability-aware self-calibration (dissertation ch. 2): small default scale.
# Paper scale: python experiments/selfcal.py --config-name selfcal_paper
seed: 0
duration: 30.0          # s, self-calibration trajectory length  [C] spec 6.10
pieces: 15              # polynomial pieces (2 s each)             [C]
degree: 6
continuity: 4
horizon: 0.1            # Taylor look-ahead Δt (s)                 [C] spec 6.5
order: 3                # Taylor order n                           [C] spec 6.4
grid_dt: 0.05           # objective trapezoid grid (s)             [C] spec 6.9
constraint_rate: 20.0   # constraint grid (Hz)                     [C] spec 2.9
max_body_rate: 3.141592653589793   # rad/s                         [C] spec 6.1
max_angular_acceleration: 5.0
max_thrust_to_weight: 1.5
min_thrust_to_weight: 0.1
maxiter: 80             # SLSQP iterations per optimisation (paper config: 200)
tol: 1.0e-6
random_feasible_fraction: 0.9   # random: scale with ~90 % feasible     [C] spec 4.2
pl_feasible_fraction: 0.2       # PL-random: scale with 10-30 % feasible
pl_min_utilisation: 0.8
num_random_inits: 3     # Fig. 2.2 initialisations (paper: 30)
num_pl_inits: 3         # Fig. 2.3 initialisations (paper: 30)
fig22_runs: 5           # EKF runs per Fig. 2.2/2.3 point (paper: 10)
mc_runs: 20             # EKF runs per representative trajectory (paper: 50)
num_trace_inits: 1      # covariance-trace optimisations (same inits as ours)
trace_imu_dt: 0.01      # IMU period inside the trace objective (s)
waypoint:
  enabled: true
  times: [0.0, 12.5, 25.0, 37.5, 50.0]
  points: [[0, 0, 10], [15, 0, 12], [15, 15, 10], [0, 15, 12], [5, 5, 10]]
  pieces_per_segment: 4
  restarts: 2           # paper: 10
  perturbation: 0.3     # std of the null-space perturbation of min-snap
  runs: 20              # paper: 50
compilation_cache: true # persistent XLA cache (~/.cache/perceptjax/jax) for re-runs
progress: true
