# Skill embeddings on the point mass at the spec's scale: 3 seeds, 1000 training episodes,
# (256, 256) networks, replay 1e6, target copy every 500 learner steps (spec §5.5).
# python experiments/embedding.py --config-name embedding_paper
defaults:
  - embedding
  - _self_
seeds: [0, 1, 2]
episodes: 1000
learner:
  hidden: [256, 256]
  target_period: 500
  capacity: 1000000
checkpoint_every: 25
