# E1 of chapter 7 with the dissertation's generator update, TRPO (spec §5: max KL 0.01,
# 10 CG iterations, damping 0.1, γ = 0.995, GAE λ = 0.97), instead of the PPO substitute;
# the value function is fitted by epochs x minibatches Adam steps per iteration:
# python experiments/imitation.py --config-name imitation_e1_trpo
defaults:
  - imitation_e1
  - _self_
learner:
  generator: trpo
  gamma: 0.995
  gae_lambda: 0.97
