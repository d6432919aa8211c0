# Skill-embedding transfer at the spec's scale (a GPU machine): 3 seeds, (256, 256) networks,
# replay 1e6, target copy every 500 learner steps, batched actors, the pre-training cap of
# 50 000 episodes and the L-wall / rail-push transfer budget of 3000 x 16 episodes
# (spring-wall: transfer_episodes=14400).
# python experiments/embedding_transfer.py --config-name embedding_transfer_paper scene=lwall
defaults:
  - embedding_transfer
  - _self_
seeds: [0, 1, 2]
pretrain_episodes: 50000
transfer_episodes: 48000
learner:
  hidden: [256, 256]
  target_period: 500
  capacity: 1000000
  actor_batching: vmap
transfer:
  hidden: [256, 256]
  target_period: 500
  capacity: 1000000
  actor_batching: vmap
checkpoint_every: 50
