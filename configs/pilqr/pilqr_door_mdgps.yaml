# Door E4 with the public GPS door settings (issue: one combined setting, 3 seeds):
# on-policy MDGPS (samples from the network from the second iteration on), constant KL
# step, PI2 covariance damping 10, PI2 epsilon 0.5, network inputs the joint angles and
# velocities (arm and door hinge), 2 x 100 network, 4 corners x 20 episodes x 20
# iterations, 100 random test positions. MDGPS-PILQR against MDGPS-LQR-FLM.
defaults:
  - pilqr_door
  - override mdgps: door
  - _self_
algorithms: [pilqr, lqr_flm]
iterations: 20
samples: 20
seeds: 3
test_episodes: 100
task:
  observation: joints
mdgps:
  on_policy: true
local:
  step_rule: constant
  covariance_damping: 10.0
  pi2_epsilon: 0.5
