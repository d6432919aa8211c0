# perceptjax.planning.selfcal_study.EvaluationConfig
fig22_runs: 5           # EKF runs per Fig. 2.2/2.3 point (paper: 10)
mc_runs: 20             # EKF runs per representative trajectory (paper: 50)
