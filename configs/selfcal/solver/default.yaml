# perceptjax.planning.selfcal.SolverConfig
maxiter: 80             # SLSQP iterations per optimisation (paper config: 200)
tol: 1.0e-6
