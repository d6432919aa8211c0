# Positive control for the point mass: goal regions of radius 0.5 m (spec: 0.2) and
# 2-s episodes (200 steps; spec: 500), everything else as the default, 3 seeds.
# At the spec's sparse setting the default run finds the goal regions too rarely for any
# check to be tested (see the chapter page); here exploration finds them.
# python experiments/embedding.py --config-name embedding_easy
defaults:
  - embedding
  - _self_
seeds: [0, 1, 2]
goal_radius: 0.5
horizon: 200
episodes: 400
eval:
  error_from: 50
