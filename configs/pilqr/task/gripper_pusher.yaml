# perceptjax.envs.TaskConfig: the gripper pusher (spec §6), T = 100.
name: gripper_pusher
conditions: [0, 2]          # one easy, one hard (top-left); null = all four
horizon: null               # null = task default (pusher 100)
# Block-goal weight of the pusher cost: none = the spec's constant 4; quadratic = 4 (t/T)^2,
# the ramp of the public GPS gripper-pusher configuration. [departure] With it PILQR brings
# the block to within 0.006-0.019 m of the goal on both easy conditions in every seed
# (single replay), where the constant weight's variants have 3-seed means of 0.025-0.104
# (README ch. 6, E1).
goal_ramp: quadratic
