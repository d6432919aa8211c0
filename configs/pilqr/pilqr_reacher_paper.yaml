# Reacher, paper budgets (spec §4, §6): PPO 72 000 and SAC 12 000 episodes (the
# dissertation's TRPO and DDPG budgets), tuned over learning rate x batch size, 3 seeds.
defaults:
  - pilqr_reacher
  - override baselines: reacher_paper
  - _self_
seeds: 3
