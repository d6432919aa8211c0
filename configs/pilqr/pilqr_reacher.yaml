# Reacher with network policies (spec E3): MDGPS with PILQR / LQR-FLM / PI2 local
# optimisers (16 conditions x 3 samples x 10 iterations = 480 episodes), against brax PPO
# and SAC (substitutes for TRPO and DDPG) on CPU-sized budgets. Paper budgets and the
# tuning grid: --config-name pilqr_reacher_paper
defaults:
  - pilqr
  - _self_
goal_ramp: none             # the pusher's block-goal ramp does not apply here
replay: single              # the measured door / reacher runs (README ch. 6) used the single replay
task: reacher
conditions: null
iterations: 10
samples: 3
pool_prior: true
# brax's reacher has gear 200: sigma0 = 0.5 flails the arm far outside any local linear
# model (LQR-FLM, N = 10, 4 conditions: final distances 0.19/0.09/0.001/0.14 after 10
# iterations, against 0.09/0.02/0.015/0.008 with 0.1). [choice]
sigma0: 0.1
# With N = 3 samples, epsilon = 1 nat is 91 % of the largest attainable KL (log 3) and puts
# nearly all weight on one sample, collapsing the covariance. [choice]
pi2_epsilon: 0.5
prior_max_clusters: 20
prior_em_iters: 100
mdgps: true
network_hidden: [32, 32]
test_episodes: 300
baselines: [ppo, sac]
ppo_episodes: 4000
sac_episodes: 2000
