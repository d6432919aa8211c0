# A semi-supervised variant of chapter 7's E1, not the method: the intention predictor p_ψ
# also learns the hidden skill labels of a small share of the expert pairs (1 %: 89 of
# the 8910 training pairs), so code i comes to mean "acts like skill i"; D_w(s, a) sees no
# intention and the labels reach the policy only through λ_I log p_ψ(i | s, a). The
# spec's generator, 3 seeds, 1000 iterations (the λ_I = 0 run ignores p_ψ, so it is left
# out):
# python experiments/imitation.py --config-name imitation_e1_semisup
defaults:
  - imitation_e1_spec
  - _self_
runs: [e1_info]
learner:
  predictor_labels: 0.01
