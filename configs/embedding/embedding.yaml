# Skill embeddings on the point mass (dissertation ch. 8): default scale (minutes on CPU).
# Paper scale, 3 seeds: python experiments/embedding.py --config-name embedding_paper
# Each block maps onto one config object of perceptjax.learning.embedding_study /
# skill_embedding; override a key as e.g. `learner.alpha2=0.1` or `eval.coverage_samples=50`.
seeds: [0]
runs: [e1_reg, e1_noreg, e2_bernoulli, e2_gaussian, e3_dup]
horizon: 500              # 10 ms steps (spec: 500)
goal_radius: 0.2          # spec: 0.2 m
episodes: 400             # training episodes per run, all actors (spec PM-dup: 1000)
learner:
  dim: 3
  hidden: [64, 64]        # spec: [256, 256]
  window: 5
  snippet: 5
  gamma: 0.99
  alpha1: 0.01
  alpha2: 0.01
  alpha3: 0.001
  action_samples: 4
  batch: 64
  lr_policy: 1.0e-4
  lr_critic: 3.0e-4
  lr_inference: 3.0e-4
  target_period: 100
  num_envs: 16
  collect_steps: 50
  updates: 100
  capacity: 200000
  embedding_ratio: true   # p(z|t)/b(z|t) in every c_k, as printed (spec §5.2)
eval:
  samples_per_task: 10
  coverage_samples: 100
  error_from: 100
checkpoint_every: 10
compilation_cache: true
progress: true
