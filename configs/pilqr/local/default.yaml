# perceptjax.control.PILQRConfig: hyperparameters of the local optimisers (spec §3.5-§3.8).
pi2_epsilon: 1.0            # PI2 KL bound (nats); must be < log(samples)
residual_kl_cap: true       # PILQR: PI2 temperature keeps the residual step within epsilon
replay_margin: null         # PILQR: clip the model replay to the samples' range +- margin x range
# PILQR: S-hat from one model replay per sample (single, public GPS) or one from every real
# state (restart, the dissertation's description; spec 3.7 allows both). [choice] With the
# goal ramp, restart: E1 0.009 / 0.048 / 0.067 / 0.096 m against single's 0.007 / 0.012 /
# 0.171 / 0.161 (3 seeds each, README ch. 6); it costs T replays per sample.
replay: restart
step_base: [0.4, 0.2]       # KL step (nats per time step) at t = 1 and t = T (spec 3.8)
covariance_damping: 2.0     # PI2 covariance damping exponent (spec 3.6: 2)
# KL step multiplier: adaptive (PILQR's residual rule / LQR-FLM's classic rule) or constant
# (mu = 1, the public GPS door setting).
step_rule: adaptive
