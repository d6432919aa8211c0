# Paper scale (spec §4): gripper pusher, 20 episodes x 20 iterations per condition, 3 seeds.
defaults:
  - pilqr
  - override prior: spec
  - _self_
iterations: 20
samples: 20
seeds: 3
task:
  conditions: null
