# Active articulation model estimation (dissertation ch. 4): default scale (minutes on CPU).
# Paper scale + 20-seed statistics: python experiments/articulation.py --config-name articulation_paper
seed: 0
particles: 500
mlesac_iterations: 3
sigma_t: 0.04            # visual std [m] (spec 2.4)
sigma_r_deg: 30.0        # visual std [deg]
gamma: 3.0               # manipulation weighting [1/rad]  [choice] spec 6.4; sweep 1,2,3,5
likelihood: exp          # exp | quad40 (authors' implementation)
log_c_free: null         # null = per scenario: 2.0 (door, eraser, drawer), 0.2 (stapler)
jitter: 0.001            # roughening std after resampling
tracker_depth_noise: 0.0  # ablation: extra std (m) along the line of sight
visual_poses: all         # per correction: all new poses, or "latest" only (ablation)
comparison_strategies: [kl, entropy, random]
comparison_runs: 5
comparison_actions: 7
comparison_mode: threshold   # the dissertation's 30-degree rule (Fig. 4.7)
scenarios: [door, eraser, locked_drawer, stapler]
scenario_actions: [4, 3, 4, 3]
scenario_runs: 5
scenario_mode: physics       # MuJoCo compliant pull, success = >= 7.5 cm along the action
scenario_strategy: kl
passive_iterations: 300      # R4 baseline: BIC over refined MLESAC fits (rigid/prismatic/rotational); 0 = skip
# E6: ML gamma of exp(-gamma*phi) for the simulated controller, from physics outcomes at
# 0..90 deg to the true tangent ([] = skip)
gamma_calibration: [drawer, door, stapler]
gamma_calibration_step_deg: 5.0
compilation_cache: true
progress: true
