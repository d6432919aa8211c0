# Walker-2D at the spec's scale: 3 seeds, 2000 iterations of 32 x 1000 steps (32 000; spec
# 25 000), 50 demonstration episodes of 1000 steps per skill, experts of 50M PPO steps.
defaults:
  - imitation_walker_gpu
  - _self_
seeds: [0, 1, 2]
horizon: 1000
iterations: 2000
learner:
  num_envs: 32
  minibatches: 8
expert:
  timesteps: 50000000
  evals: 20
