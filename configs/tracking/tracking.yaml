# Occlusion-aware multi-robot target tracking (dissertation ch. 3): small default scale.
# Paper scale: python experiments/tracking.py --config-name tracking_paper
# Groups (one library object each): scene -> multirobot.TrackingScene,
# cost -> tracking.TrackingCost, planner -> tracking_study.PlannerSettings,
# evaluation -> tracking_study.EvaluationSettings; override e.g. planner.kappa=10.
defaults:
  - scene: default
  - cost: default
  - planner: default
  - evaluation: default
  - _self_

seed: 0
runs: 2                 # episodes per configuration (paper: 10)
targets: [figure_eight, spiral, random_walk]
steps: [150, 150, 150]  # per target (paper: 200, 400, 400)
methods: [level, lattice, random, no_occ, ours]
horizon: 2              # Table 3.1's horizon (its team: scene.num_robots)
horizons: [2]           # Fig. 3.4 (paper: 2, 5, 10; default kept short)
team_sizes: [1, 3, 5]   # Fig. 3.6
devices: 0              # devices the batch is split over (0: every visible one)
batch: map              # map: each device runs its episodes one after another; vmap: vectorised
cpu_devices: 0          # split the host CPU into this many devices first (0: one)
compilation_cache: true
progress: true
