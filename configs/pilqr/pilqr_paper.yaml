# Paper scale (spec §4): gripper pusher, 20 episodes x 20 iterations per condition, 3 seeds.
defaults:
  - pilqr
  - _self_
iterations: 20
samples: 20
seeds: 3
conditions: null
prior_max_clusters: 20
prior_em_iters: 100
