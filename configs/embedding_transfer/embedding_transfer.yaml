# Skill-embedding transfer on the 7-DoF manipulation scenes (dissertation ch. 8): CPU scale.
# Paper scale: python experiments/embedding_transfer.py --config-name embedding_transfer_paper
# scene: spring_wall | lwall | rail_push. Each block maps onto a config object of
# perceptjax.learning.embedding_transfer / skill_embedding; override as `learner.alpha2=0.1`.
scene: lwall
seeds: [0]
methods: [ours, no_inference, task_selection, from_scratch]
horizon: 150              # 20 Hz steps (spec: 150)
arm_start: rest           # rest (brax's zero pose) | near_block (tip beside the block) [departure]
pretrain_episodes: 160    # spec: until each task succeeds in 80 % of episodes, <= 50 000
transfer_episodes: 160    # spec: spring-wall 900 x 16, L-wall and rail-push 3000 x 16
learner:                  # pre-training (family / alphas set per method)
  dim: 3
  hidden: [64, 64]        # spec: [256, 256]
  window: 5
  snippet: 5
  gamma: 0.99
  alpha1: 0.01
  alpha2: 0.01
  alpha3: 0.001
  batch: 64
  target_period: 100
  num_envs: 16
  collect_steps: 50
  updates: 100
  capacity: 100000
  actor_batching: map     # CPU: actors one after the other (vmapped MJX of a 7-DoF arm is slow on CPU)
transfer:                 # the high-level (and from-scratch) learner
  family: none
  alpha1: 0.0
  alpha2: 0.0
  alpha3: 0.001           # spec §6: a small entropy weight
  hidden: [64, 64]
  target_period: 100
  num_envs: 16
  collect_steps: 50
  updates: 100
  capacity: 100000
  batch: 64
  policy_init_log_std: -1.1
  actor_batching: map
embedding_scale: 3.0
eval_episodes: 10
coverage_episodes: 10
resample_every: 50
success_share: 0.8
checkpoint_every: 10
compilation_cache: true
progress: true
