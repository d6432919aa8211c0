# Reacher, paper budgets (spec §4, §6): PPO 72 000 and SAC 12 000 episodes (the
# dissertation's TRPO and DDPG budgets), tuned over learning rate x batch size, 3 seeds.
defaults:
  - pilqr_reacher
  - _self_
seeds: 3
ppo_episodes: 72000
sac_episodes: 12000
baseline_learning_rates: [1e-4, 3e-4, 1e-3]
baseline_batch_sizes: [64, 256]
baseline_seeds: 3
