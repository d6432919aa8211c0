# Door E4 with the public GPS door settings (issue: one combined setting, 3 seeds):
# on-policy MDGPS (samples from the network from the second iteration on), constant KL
# step rule, PI2 covariance damping 10, PI2 epsilon 0.5, 2 x 100 network, 4 corners x 20
# episodes x 20 iterations, 100 random test positions. MDGPS-PILQR against MDGPS-LQR-FLM.
# Network input: the whole TVLG state (the default) [departure from the GPS door's joint
# angles and velocities]: the arm starts in the same configuration from every base and
# only contact depends on the base, so a network that sees the joints alone moves the hook
# to the same place from every base, while the handle, relative to the arm, moves with the
# base (up to 0.28 m between opposite corners)
# (task.observation=joints gives that input).
defaults:
  - pilqr_door
  - override mdgps: door
  - _self_
algorithms: [pilqr, lqr_flm]
iterations: 20
samples: 20
seeds: 3
test_episodes: 100
mdgps:
  on_policy: true
local:
  step_rule: constant
  covariance_damping: 10.0
  pi2_epsilon: 0.5
