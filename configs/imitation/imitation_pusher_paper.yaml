# E7 near the spec's batch (25 000 steps per iteration): 256 episodes of 100 steps (32
# minibatches must divide it), 3 seeds.
# The spec names no iteration count for this task; 2000 as for Walker [choice].
defaults:
  - imitation_pusher
  - _self_
seeds: [0, 1, 2]
iterations: 2000
learner:
  num_envs: 256
checkpoint_every: 25
