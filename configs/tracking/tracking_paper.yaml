# Occlusion-aware multi-robot target tracking (dissertation ch. 3): paper scale (10 runs, full episodes).
# Default (small) scale: python experiments/tracking.py
defaults:
  - scene: default
  - cost: default
  - planner: default
  - evaluation: default
  - _self_

seed: 0
runs: 10
targets: [figure_eight, spiral, random_walk]
steps: [200, 400, 400]
methods: [level, lattice, random, no_occ, ours]
horizon: 2
horizons: [2, 5, 10]
team_sizes: [1, 3, 5]   # Fig. 3.6
devices: 0              # devices the batch is split over (0: every visible one)
batch: map              # map: each device runs its episodes one after another; vmap: vectorised
cpu_devices: 0          # split the host CPU into this many devices first (0: one)
compilation_cache: true
progress: true
