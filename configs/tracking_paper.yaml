# Occlusion-aware multi-robot target tracking (dissertation ch. 3): paper scale (10 runs, full episodes).
# Default (small) scale: python experiments/tracking.py
seed: 0
runs: 10
targets: [figure_eight, spiral, random_walk]
steps: [200, 400, 400]
methods: [level, lattice, random, no_occ, ours]
num_robots: 3
horizon: 2
horizons: [2, 5, 10]
team_sizes: [1, 3, 5]   # Fig. 3.6
kappa: 20.0             # sigmoid slope (1/m); spec [C] 10, 20 chosen on tuning seeds (7.6)
alpha: 1000.0           # weight on trace(target position cov.)    [C] spec 7.8
beta: 10.0              # collision weight
gamma: 0.01             # control-effort weight
d_max: 0.5              # collision distance (m)                   [C] spec 7.7
ground_clearance: 0.0   # >0: the ground as an obstacle, beta*max(g - z, 0)^2 (off in the dissertation)
clamp_noise_at_near_plane: false  # ablation: quartic noise clamped at the near plane
margin: 0.0             # plan with the sigmoid shifted this far inside the visible region (m)
near_plane_margin: 0.0  # plan with the near plane raised this far (m); world and filter keep 0.5 m
altitude_floor: 0.5     # m: planners keep the quadrotors above it (box on u_z); 0 = none [C]
continuation: true      # ours: also start from the frustum-only solution, keep the cheaper
information: gain       # planner's availability use: gain (Eq. 3.5, δ² weight) | expected (δ weight)
max_iter: 20            # projected-Newton iterations per MPC step [C] spec 3.8
ftol: 1.0e-5            # stop when an iteration gains < ftol (1 + |cost|)
samples: 0              # N_s for sampling baselines; 0 = match ours' optimisation time
timing_steps: 30
low_altitude: 0.3       # log steps with a quadrotor below this (m) [C] spec 7.23
compilation_cache: true
progress: true
