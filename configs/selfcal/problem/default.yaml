# perceptjax.planning.selfcal.ProblemConfig
horizon: 0.1            # Taylor look-ahead Δt (s)                 [C] spec 6.5
order: 3                # Taylor order n                           [C] spec 6.4
grid_dt: 0.05           # objective trapezoid grid (s)             [C] spec 6.9
constraint_rate: 20.0   # constraint grid (Hz)                     [C] spec 2.9
trace_imu_dt: 0.01      # IMU period inside the trace objective (s)
