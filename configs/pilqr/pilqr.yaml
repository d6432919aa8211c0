# PILQR vs LQR-FLM vs PI2 (dissertation ch. 6): default scale (minutes on two CPU cores).
# Paper scale (20 x 20 episodes per condition, 3 seeds): --config-name pilqr_paper
task: gripper_pusher        # gripper_pusher | reacher | point_mass
algorithms: [pilqr, lqr_flm, pi2]
conditions: [0, 2]          # one easy, one hard (top-left); null = all four
iterations: 15
samples: 20                 # episodes per condition per iteration (spec: 20)
pi2_sample_multiplier: 1    # A.1.4: PI2 with 10x samples
# Initial exploration std (normalised actions). [choice] The spec suggests 0.5; on this
# pusher (constant goal weight, single replay, 15 x 20 episodes, conditions 0 / 2, one
# seed) 0.5 gave PILQR 0.241 / 0.562 m and
# 0.2 gave 0.068 / 0.046 m (LQR-FLM 0.170 / 0.419, PI2 0.112 / 0.284); seed=1: PILQR
# 0.053 / 0.182, LQR-FLM 0.099 / 0.149, PI2 0.131 / 0.431.
sigma0: 0.2
pi2_epsilon: 1.0            # PI2 KL bound (nats); must be < log(samples)
pi2_residual_kl_cap: true   # PILQR: PI2 temperature keeps the residual step within epsilon
replay_margin: null         # PILQR: clip the model replay to the samples' range +- margin x range
# PILQR: S-hat from one model replay per sample (single, public GPS) or one from every real
# state (restart, the dissertation's description; spec 3.7 allows both). [choice] With the
# goal ramp, restart: E1 0.009 / 0.048 / 0.067 / 0.096 m against single's 0.007 / 0.012 /
# 0.171 / 0.161 (3 seeds each, README ch. 6); it costs T replays per sample.
replay: restart
prior_buffer: 20            # trajectories per condition in the GMM prior
prior_max_clusters: 8       # spec: 20 (paper config); 8 keeps EM cheap on two CPU cores
prior_em_iters: 30          # spec: 100 (paper config)
pool_prior: false           # pool the prior over conditions (reacher, N = 3)
seeds: 1
seed: 0
mdgps: false                # train a global network policy with MDGPS (reacher, door)
network_hidden: [32, 32]    # MDGPS network (spec: reacher 2x32, door 2x100)
sgd_steps: 2000             # S-step Adam steps per iteration
# Whiten the network's inputs (mean / std of the first S-step's data, public GPS practice).
# [choice] Off: on the reacher (MDGPS-PILQR, one seed) the network ended at 0.117 m with it
# and 0.158 m re-fitting it every S-step, against 0.085 m without (README ch. 6).
network_whitening: false
test_episodes: 300          # network evaluation on random conditions (spec: reacher 300, door 100)
baselines: []               # with mdgps: ppo, sac (brax.training; substitutes for TRPO, DDPG)
ppo_episodes: 72000
sac_episodes: 12000
baseline_learning_rates: [3e-4]
baseline_batch_sizes: [64]
baseline_seeds: 1
baseline_evals: 8           # evaluations along each PPO / SAC learning curve
sac_grad_updates: null      # SAC gradient steps per step of its 64 envs; null = 64 (one per transition)
# Block-goal weight of the pusher cost: none = the spec's constant 4; quadratic = 4 (t/T)^2,
# the ramp of the public GPS gripper-pusher configuration. [departure] With it PILQR brings
# the block to within 0.006-0.019 m of the goal on both easy conditions in every seed
# (single replay), where the constant weight's variants have 3-seed means of 0.025-0.104
# (README ch. 6, E1).
goal_ramp: quadratic
step_base: [0.4, 0.2]       # KL step (nats per time step) at t = 1 and t = T (spec 3.8)
covariance_damping: 2.0     # PI2 covariance damping exponent (spec 3.6: 2)
horizon: null               # null = task default (pusher 100, reacher 50)
compilation_cache: true
progress: true
