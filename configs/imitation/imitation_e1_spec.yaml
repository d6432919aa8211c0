# E1 of chapter 7 with the dissertation's generator as the spec states it: TRPO (max KL
# 0.01, 10 CG iterations, damping 0.1, γ = 0.995, GAE λ = 0.97) on a Gaussian policy with
# a state-independent log σ (σ₀ = 1, actions clipped to [-1, 1]) in place of brax's
# tanh-squashed, state-dependent scale:
# python experiments/imitation.py --config-name imitation_e1_spec
defaults:
  - imitation_e1_trpo
  - _self_
learner:
  policy_distribution: gaussian
  policy_init_std: 1.0
