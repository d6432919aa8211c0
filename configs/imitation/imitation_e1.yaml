# E1 of chapter 7 (2 targets; intention cost and plain GAIL) with 3 seeds and 1000
# iterations each (the dissertation's separation appears near iteration 1000):
# python experiments/imitation.py --config-name imitation_e1
defaults:
  - imitation
  - _self_
seeds: [0, 1, 2]
runs: [e1_info, e1_gail]
iterations: 1000
