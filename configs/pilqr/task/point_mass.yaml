# perceptjax.envs.TaskConfig: the fast 2-D point mass (tests, tutorials), T = 30.
name: point_mass
conditions: null
horizon: null
goal_ramp: none
