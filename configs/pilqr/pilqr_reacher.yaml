# Reacher with network policies (spec E3): MDGPS with PILQR / LQR-FLM / PI2 local
# optimisers (16 conditions x 3 samples x 10 iterations = 480 episodes), against brax PPO
# and SAC (substitutes for TRPO and DDPG) on CPU-sized budgets. Paper budgets and the
# tuning grid: --config-name pilqr_reacher_paper
defaults:
  - pilqr
  - override task: reacher
  - override prior: spec
  - override mdgps: default
  - override baselines: reacher
  - _self_
iterations: 10
samples: 3
# brax's reacher has gear 200: sigma0 = 0.5 flails the arm far outside any local linear
# model (LQR-FLM, N = 10, 4 conditions: final distances 0.19/0.09/0.001/0.14 after 10
# iterations, against 0.09/0.02/0.015/0.008 with 0.1). [choice]
sigma0: 0.1
test_episodes: 300
local:
  # With N = 3 samples, epsilon = 1 nat is 91 % of the largest attainable KL (log 3) and
  # puts nearly all weight on one sample, collapsing the covariance. [choice]
  pi2_epsilon: 0.5
  replay: single            # the measured door / reacher runs (README ch. 6) used the single replay
prior:
  pool: true
