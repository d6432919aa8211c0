# Gripper-pusher with an actuated gripper (dissertation ch. 7, E7): CPU scale (minutes).
# Spec scale (25 000 steps per iteration, 3 seeds): --config-name imitation_pusher_paper
seeds: [0]
runs: [e7_info, e7_gail]
horizon: 100              # 0.05-s steps (spec: T = 100)
iterations: 60            # [choice] CPU scale; the spec gives no count for this task
train_mode: mixed         # learner resets: half grasp starts, half block-in-hand starts
episodes_per_skill: 100   # scripted demonstrations per skill (spec: 100)
learner:
  lambda_i: 1.0
  lambda_h: 0.0
  reward_form: log
  policy_hidden: [100, 100]
  value_hidden: [100, 100]
  disc_hidden: [100, 100]
  predictor_hidden: [100, 100]
  num_envs: 64            # 64 episodes x 100 steps = 6400 steps per iteration (spec: 25 000)
  noise_std: 0.5
  noise_anneal: 0.8
  noise_adaptive: false    # true: sigma_n x1.1 while held-out D accuracy > 0.8, x0.9 below 0.6
  std_floor: 0.0          # floor (raw units) on the expert std that D and the predictor divide by
  disc_steps: 5
  predictor_steps: 5
  disc_batch: 1024
  lr_policy: 3.0e-4
  epochs: 10
  minibatches: 32
  clip: 0.2
  gamma: 0.99
  gae_lambda: 0.95
eval:
  episodes: 100
  goal_radius: 0.05
  switch_step: 50
  plot_episodes: 6
checkpoint_every: 10
demo_cache: ~/.cache/perceptjax/imitation
compilation_cache: true
progress: true
