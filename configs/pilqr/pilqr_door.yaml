# Door opening with TVLG policies (spec E2): PILQR vs LQR-FLM from the four corners of the
# base square. CPU-sized default; paper budgets (20 x 20 episodes, 3 seeds, PI2 too):
# --config-name pilqr_door_paper
defaults:
  - pilqr
  - override task: door_opening
  - _self_
algorithms: [pilqr, lqr_flm]
iterations: 12
samples: 10
sigma0: 0.2
local:
  pi2_epsilon: 1.0
  replay: single            # the measured door / reacher runs (README ch. 6) used the single replay
