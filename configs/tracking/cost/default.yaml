# perceptjax.planning.tracking.TrackingCost: the weights of Eq. 3.6.
alpha: 1000.0           # weight on trace(target position cov.)    [C] spec 7.8
beta: 10.0              # collision weight
gamma: 0.01             # control-effort weight
d_max: 0.5              # collision distance (m)                   [C] spec 7.7
ground: 0.0             # >0: the ground as an obstacle, beta*max(g - z, 0)^2 (off in the dissertation)
information: gain       # planner's availability use: gain (Eq. 3.5, δ² weight) | expected (δ weight)
