# Humanoid at the spec's scale: 3 seeds, 2000 iterations of 64 x 1000 steps (64 000; spec
# 50 000), 50 demonstration episodes per skill, experts of 100M PPO steps.
defaults:
  - imitation_walker_paper
  - _self_
robot: humanoid
learner:
  num_envs: 64
  minibatches: 8
expert:
  timesteps: 100000000
