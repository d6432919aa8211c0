# perceptjax.learning.baselines.BaselineSweep: brax PPO and SAC (substitutes for TRPO and
# DDPG) on CPU-sized budgets; needs an mdgps network (the comparison is network vs network).
algorithms: [ppo, sac]
ppo_episodes: 4000
sac_episodes: 2000
learning_rates: [3e-4]
batch_sizes: [64]
seeds: 1
evals: 8                    # evaluations along each PPO / SAC learning curve
sac_grad_updates: null      # SAC gradient steps per step of its 64 envs; null = 64 (one per transition)
