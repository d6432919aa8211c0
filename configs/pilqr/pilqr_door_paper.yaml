# Door opening at the spec's budgets (§4): 4 corners x 20 episodes x 20 iterations
# (1600 episodes), spec prior, 3 seeds, PILQR / LQR-FLM / PI2.
defaults:
  - pilqr_door
  - override prior: spec
  - _self_
algorithms: [pilqr, lqr_flm, pi2]
iterations: 20
samples: 20
seeds: 3
