# perceptjax.planning.selfcal.PhysicalLimits
max_thrust_to_weight: 1.5
max_body_rate: 3.141592653589793   # rad/s                         [C] spec 6.1
max_angular_acceleration: 5.0
min_thrust_to_weight: 0.1
