# perceptjax.envs.TaskConfig: door opening from the four corners of the base square, T = 100.
name: door_opening
conditions: null            # all four corners
horizon: null
goal_ramp: none
observation: state          # network input: state (the TVLG state, 28) | joints (q, qdot, 14)
