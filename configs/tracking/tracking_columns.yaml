# Positive control (ch. 3): static columns where the relay chain to the figure eight's lobe
# tips must pass, and the random walk as the no-harm case; 30 paired runs per method.
# Sensors, noise and team as in tracking_paper. The static-oracle pre-check runs first
# (evaluation.oracle_points); results.json has checks.columns with the comparison's gates.
defaults:
  - scene: default
  - cost: default
  - planner: default
  - evaluation: default
  - _self_

# Columns moved from the issue's (±1.0, 0): with a 57° × 43° view and 3 m range no relay
# chain reaches the lobe tips, so nothing passes x = ±1 (static-oracle gap 1.00 on all
# points). Four columns at (±0.7, ±0.5), on the relay lines to (±1.41, ±1), block the
# frustum-only configurations most (screened over 20 placements; docs ch. 3).
scene:
  columns: [[0.7, 0.5, 0.15, 3.5], [-0.7, 0.5, 0.15, 3.5], [0.7, -0.5, 0.15, 3.5], [-0.7, -0.5, 0.15, 3.5]]
planner:
  margin: 0.1             # the sigmoid 0.1 m inside the visible region (both planners)
evaluation:
  oracle_points: 40

seed: 0
runs: 30
targets: [figure_eight, random_walk]
steps: [200, 400]
methods: [no_occ, ours]
horizon: 2
horizons: [2]
team_sizes: [3]
devices: 0              # devices the batch is split over (0: every visible one)
batch: map              # map: each device runs its episodes one after another; vmap: vectorised
cpu_devices: 2          # one CPU device per core of a two-core machine
compilation_cache: true
progress: true
