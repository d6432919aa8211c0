# A fixed-point test of chapter 7's E1, not the method: start from the labelled diagnostic
# (imitation_e1_oracle: conditional GAIL, D_w(s, a, i) given the hidden skill labels) after
# 1000 iterations, where intention i goes to target i, and go on for 1000 iterations with
# the method (D_w(s, a), no labels), with and without the intention cost. π, V, the
# normaliser and p_ψ carry over; D_w and the iteration counter start afresh (the instance
# noise anneals again from σ₀). The spec's generator, 3 seeds:
# python experiments/imitation.py --config-name imitation_e1_labelstart
# The labelled runs are trained here, unless label_start_from=<an imitation_e1_oracle run
# folder> names a folder that holds them (copied, not trained again).
defaults:
  - imitation_e1_spec
  - _self_
runs: [e1_info_labelstart, e1_gail_labelstart]
label_start_iterations: 1000
