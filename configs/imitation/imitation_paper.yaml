# Multi-modal imitation on the reacher at the spec's scale: every run, 3 seeds, 3000
# iterations (python experiments/imitation.py --config-name imitation_paper).
defaults:
  - imitation
  - _self_
seeds: [0, 1, 2]
runs: [e1_info, e1_gail, e2_cat, e2_cont, e2_gail, e3_one]
iterations: 3000
