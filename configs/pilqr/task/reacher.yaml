# perceptjax.envs.TaskConfig: brax's reacher with 16 fixed target conditions, T = 50.
name: reacher
conditions: null            # all 16
horizon: null
goal_ramp: none             # the pusher's block-goal ramp does not apply here
