# E6: ML gamma of exp(-gamma*phi) for the simulated controller, from physics outcomes at
# 0..90 deg to the true tangent (articulation_study.CalibrationConfig).
scenarios: [drawer, door, stapler]   # [] = skip
step_deg: 5.0
