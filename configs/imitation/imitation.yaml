# Multi-modal imitation on the reacher (dissertation ch. 7): default scale (minutes on CPU).
# Paper scale, all runs, 3 seeds: python experiments/imitation.py --config-name imitation_paper
# Each block maps onto one config object of perceptjax.learning.imitation_study / gail /
# imitation_experts; override a key as e.g. `learner.lambda_i=3` or `eval.episodes=50`.
seeds: [0]
runs: [e1_info, e1_gail]
horizon: 50               # 0.02-s steps [choice]
iterations: 300           # spec: 3000 (separation near 1000 with TRPO)
learner:
  lambda_i: 1.0           # λ_I of the intention runs (the GAIL runs use 0); spec sweep 0.1-3
  lambda_h: 0.0
  reward_form: log
  policy_hidden: [100, 100]
  value_hidden: [100, 100]
  disc_hidden: [100, 100]
  predictor_hidden: [100, 100]
  num_envs: 128           # 128 episodes x 50 steps = 6400 steps per iteration (spec: 5000)
  noise_std: 0.5
  noise_anneal: 0.8
  disc_steps: 5
  predictor_steps: 5
  disc_batch: 1024
  lr_policy: 3.0e-4
  epochs: 10
  minibatches: 32
  clip: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  predictor_noise: 0.0    # σ_p on p_ψ's training inputs (0: the method; an E1 ablation)
  generator: ppo          # policy update: ppo (the spec's substitute) or trpo (the dissertation's)
  max_kl: 0.01            # TRPO only: trust region, CG iterations, Fisher damping (GAIL's)
  cg_iterations: 10
  cg_damping: 0.1
  policy_distribution: tanh_normal  # π_θ: tanh_normal (brax's PPO policy) or gaussian (the
  policy_init_std: 1.0              # spec's: state-independent log σ, σ₀ here; actions clipped)
  policy_std_bounds: []             # gaussian only: [lo, hi] clamps σ (lo = hi fixes it) [departure]
  disc_grad_penalty: 0.0            # γ of an R1 penalty on D's input gradient (0: the method)
  disc_conditioning: none           # none (the method), label: D(s, a, i) with the hidden skill
                                    # labels, oracle conditional GAIL (a diagnostic), or
                                    # label_separate: one D per label, no shared weights [departure]
  bc_steps: 0                       # behaviour-cloning steps at init, codes from the prior [departure]
  policy_conditioning: input        # input (the method: the code in π's input) or separate: one
                                    # policy network per intention, no shared weights [departure]
  advantage_normalization: batch    # TRPO's advantage standardisation: batch (the method) or
                                    # intention: within each intention's episodes [departure]
  predictor_input: state_action     # state_action (the method: p(i | s, a)) or state: p(i | s) [departure]
  predictor_labels: 0.0             # share of expert pairs whose skill labels p_ψ also learns
                                    # (0: the method; > 0: semi-supervised) [departure]
  predictor_label_weight: 1.0       # weight of their cross-entropy (predictor_labels > 0 only)
  predictor_generator_weight: 1.0   # weight of the generator triples' (1: the method; 0 with
                                    # labels: p_ψ a supervised skill classifier) [departure]
expert:
  kind: ppo
  timesteps: 3000000
  episodes_per_skill: 100
eval:
  episodes: 100
  success_radius: 0.02
  continuous_values: 11   # intention values -1, -0.8, ..., 1 (continuous latent)
  plot_episodes: 6
checkpoint_every: 25
demo_cache: ~/.cache/perceptjax/imitation   # the expert and demonstrations, shared by runs
compilation_cache: true
progress: true
