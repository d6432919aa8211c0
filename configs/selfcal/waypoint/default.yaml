# perceptjax.planning.selfcal_study.WaypointConfig
enabled: true
times: [0.0, 12.5, 25.0, 37.5, 50.0]
points: [[0, 0, 10], [15, 0, 12], [15, 15, 10], [0, 15, 12], [5, 5, 10]]
pieces_per_segment: 4
restarts: 2           # paper: 10
perturbation: 0.3     # std of the null-space perturbation of min-snap
runs: 20              # paper: 50
