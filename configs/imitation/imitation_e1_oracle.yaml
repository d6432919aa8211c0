# A diagnostic of chapter 7's E1, not the method: conditional GAIL with the hidden skill
# labels. D_w(s, a, i) sees the intention code, the expert pairs carry the one-hot of
# their skill label, so intention i is asked to imitate skill i; the spec's generator
# (TRPO, Gaussian policy with a state-independent log σ), 3 seeds, 1000 iterations:
# python experiments/imitation.py --config-name imitation_e1_oracle
defaults:
  - imitation_e1_spec
  - _self_
runs: [e1_gail]
learner:
  disc_conditioning: label
