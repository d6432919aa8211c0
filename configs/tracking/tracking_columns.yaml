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

scene:
  columns: [[1.0, 0.0, 0.15, 3.5], [-1.0, 0.0, 0.15, 3.5]]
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
