# The filter's sensor model (spec 2.4; articulation_study.SensorConfig).
sigma_t: 0.04            # visual std [m] (spec 2.4)
sigma_r_deg: 30.0        # visual std [deg]
gamma: 3.0               # exp model only: weighting [1/rad], spec 6.4; sweep 1,2,3,5
likelihood: quad40       # quad40 (authors' implementation, acceptance) | exp
log_c_free: null         # null = per scenario: 2.1 door, 2.0 eraser/drawer, 0.2 stapler
