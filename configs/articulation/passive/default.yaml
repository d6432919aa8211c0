# R4 baseline: BIC over refined MLESAC fits (rigid/prismatic/rotational; articulation_study.PassiveConfig).
iterations: 300          # MLESAC candidates per type; 0 = skip
refine_steps: 30         # damped-Newton refinement steps of the best candidate
