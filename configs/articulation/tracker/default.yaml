# The simulated marker tracker (articulation_study.TrackerConfig).
depth_noise: 0.0         # ablation: extra std (m) along the line of sight
