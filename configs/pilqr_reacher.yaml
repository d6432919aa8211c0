# Reacher with network policies (spec E3): MDGPS with PILQR / LQR-FLM / PI2 local
# optimisers (16 conditions x 3 samples x 10 iterations = 480 episodes), against brax PPO
# and SAC (substitutes for TRPO and DDPG) on CPU-sized budgets. Paper budgets and the
# tuning grid: --config-name pilqr_reacher_paper
defaults:
  - pilqr
  - _self_
task: reacher
conditions: null
iterations: 10
samples: 3
pool_prior: true
prior_max_clusters: 20
prior_em_iters: 100
mdgps: true
network_hidden: [32, 32]
test_episodes: 300
baselines: [ppo, sac]
ppo_episodes: 4000
sac_episodes: 2000
