# The particle belief (spec 2.8; articulation_study.BeliefConfig).
particles: 500           # a positive multiple of 4
mlesac_iterations: 3
jitter: 0.001            # roughening std after resampling
visual_poses: latest     # per correction after the demo: "latest" pose (authors' code) or "all"
free_prior: scenario     # free-body prior weight: scenario | share (1/4) | particle (1/N)
