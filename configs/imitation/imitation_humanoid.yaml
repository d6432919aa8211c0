# Multi-modal imitation on Humanoid (dissertation ch. 7, E5 / E6 / E8): a CPU smoke scale
# (the experts do not learn at this budget). Spec scale: --config-name imitation_humanoid_paper.
defaults:
  - imitation_walker
  - _self_
robot: humanoid           # skills forward, backward, balance (K = 3)
horizon: 50               # brax steps of 0.015 s
iterations: 10
expert:
  timesteps: 50000
