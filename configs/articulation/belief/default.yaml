# The particle belief (spec 2.8; articulation_study.BeliefConfig).
particles: 500           # a positive multiple of 4
mlesac_iterations: 3
jitter: 0.001            # roughening std after resampling
visual_poses: all        # per correction: all new poses, or "latest" only (ablation)
