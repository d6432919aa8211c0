# perceptjax.learning.baselines.BaselineSweep at the paper budgets (spec §4, §6): PPO 72 000
# and SAC 12 000 episodes (the dissertation's TRPO and DDPG budgets), tuned over learning
# rate x batch size, 3 seeds.
defaults:
  - reacher
  - _self_
ppo_episodes: 72000
sac_episodes: 12000
learning_rates: [1e-4, 3e-4, 1e-3]
batch_sizes: [64, 256]
seeds: 3
