# PILQR vs LQR-FLM vs PI2 (dissertation ch. 6): default scale (minutes on two CPU cores).
# Paper scale (20 x 20 episodes per condition, 3 seeds): --config-name pilqr_paper
task: gripper_pusher        # gripper_pusher | reacher | point_mass
algorithms: [pilqr, lqr_flm, pi2]
conditions: null            # null = all conditions of the task
iterations: 5
samples: 10                 # episodes per condition per iteration
pi2_sample_multiplier: 1    # A.1.4: PI2 with 10x samples
sigma0: 0.5                 # initial exploration std (normalised actions)  [choice]
prior_buffer: 20            # trajectories per condition in the GMM prior
pool_prior: false           # pool the prior over conditions (reacher, N = 3)
seeds: 1
seed: 0
horizon: null               # null = task default (pusher 100, reacher 50)
compilation_cache: true
progress: true
