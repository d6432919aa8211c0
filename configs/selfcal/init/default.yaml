# perceptjax.planning.selfcal_study.InitConfig
random_feasible_fraction: 0.9   # random: scale with ~90 % feasible     [C] spec 4.2
pl_feasible_fraction: 0.2       # PL-random: scale with 10-30 % feasible
pl_min_utilisation: 0.8
num_random_inits: 3     # Fig. 2.2 initialisations (paper: 30)
num_pl_inits: 3         # Fig. 2.3 initialisations (paper: 30)
num_trace_inits: 1      # covariance-trace optimisations (same inits as ours)
