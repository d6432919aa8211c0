# Pusher E1' (issue: settings of the public GPS gripper-pusher configs, as one combined
# setting): all four conditions, 20 iterations x 20 episodes = 400 per condition, GPS's PD
# initial controller with saturating exploration noise, KL step 0.6 -> 0.2, PI2 covariance
# damping 10, PI2 epsilon 1, warm-started GMM prior. 3 seeds: seeds=3.
defaults:
  - pilqr
  - _self_
iterations: 20
samples: 20
sigma0: 1.0                 # exploration std of the PD controller (actions clip at +-1)
init:
  kind: pd
  pos_gain: 10.0
  vel_gain: 0.1
task:
  conditions: null          # all four
local:
  step_base: [0.6, 0.2]
  covariance_damping: 10.0
  pi2_epsilon: 1.0
