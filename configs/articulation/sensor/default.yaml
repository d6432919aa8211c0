# The filter's sensor model (spec 2.4; articulation_study.SensorConfig).
sigma_t: 0.04            # visual std [m] (spec 2.4)
sigma_r_deg: 30.0        # visual std [deg]
gamma: 3.0               # manipulation weighting [1/rad]  [choice] spec 6.4; sweep 1,2,3,5
likelihood: exp          # exp | quad40 (authors' implementation)
log_c_free: null         # null = per scenario: 2.0 (door, eraser, drawer), 0.2 (stapler)
