# perceptjax.planning.tracking_study.EvaluationSettings: measured besides the episodes.
timing_steps: 30        # closed-loop steps per timed episode (MPC step time)
low_altitude: 0.3       # log steps with a quadrotor below this (m) [C] spec 7.23
oracle_points: 0        # static-oracle pre-check on this many figure-eight points (0: skip)
calibration_teams: []    # team sizes whose planner calibration is measured (e.g. [5])
