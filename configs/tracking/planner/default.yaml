# perceptjax.planning.tracking_study.PlannerSettings: shared by every method's planner.
kappa: 20.0             # sigmoid slope (1/m); spec [C] 10, 20 chosen on tuning seeds (7.6)
margin: 0.0             # plan with the sigmoid shifted this far inside the visible region (m)
near_plane_margin: 0.0  # plan with the near plane raised this far (m); world and filter keep 0.5 m
altitude_floor: 0.5     # m: planners keep the quadrotors above it (box on u_z); 0 = none [C]
continuation: true      # ours: also start from the frustum-only solution, keep the cheaper
max_iter: 20            # projected-Newton iterations per MPC step [C] spec 3.8
ftol: 1.0e-5            # stop when an iteration gains < ftol (1 + |cost|)
samples: 0              # N_s for sampling baselines; 0 = match ours' optimisation time
