# Multi-modal imitation on Walker-2D (dissertation ch. 7, E4 / E6 / E8): CPU scale, about
# 18 minutes on two cores (14 of them the experts, 150k PPO steps each; nothing passes).
# One GPU (10 min): --config-name imitation_walker_gpu. Spec scale: imitation_walker_paper.
robot: walker2d           # skills forward, backward, jump (intentions K = 3)
seeds: [0]
runs: [info, gail]
horizon: 100              # brax steps of 0.008 s (spec choice: 1000)
iterations: 20            # spec: 2000
learner:
  lambda_i: 1.0
  lambda_h: 0.0
  reward_form: log
  policy_hidden: [100, 100]
  value_hidden: [100, 100]
  disc_hidden: [100, 100]
  predictor_hidden: [100, 100]
  num_envs: 16            # 16 episodes x 100 steps per iteration (spec: 25 000 steps)
  noise_std: 0.5
  noise_anneal: 0.8
  noise_adaptive: false
  std_floor: 0.0
  disc_steps: 5
  predictor_steps: 5
  disc_batch: 1024
  lr_policy: 3.0e-4
  epochs: 10
  minibatches: 4
  clip: 0.2
  gamma: 0.99
  gae_lambda: 0.95
expert:                   # brax PPO, unchanged, one expert per skill
  timesteps: 150000
  episode_length: 200      # PPO's training and evaluation episodes (brax: 1000)
  terminate: true         # brax's early termination while training the experts [choice]
  num_envs: 64
  batch_size: 64
  minibatches: 4
  unroll: 10
  updates_per_batch: 4
  learning_rate: 3.0e-4
  entropy_cost: 1.0e-3
  discounting: 0.97
  reward_scaling: 1.0
  policy_hidden: [32, 32, 32, 32]
  value_hidden: [256, 256, 256, 256, 256]
  evals: 4
  eval_envs: 16
  episodes_per_skill: 16  # spec choice: 50
eval:
  episodes: 16            # spec: 100 per intention
  plot_episodes: 4
checkpoint_every: 10
demo_cache: ~/.cache/perceptjax/imitation
compilation_cache: true
progress: true
