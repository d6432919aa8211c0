# Paper scale (spec §5): 500 labelled grasps, 100 regrasp samples per REPS update, 10
# updates, 100 evaluation trials, the full transfer set (1380 / 1035 / 936), 3 seeds.
defaults:
  - regrasping
  - _self_

seeds: [0, 1, 2]
scene:
  shake_repeats: 3
features: {ksvd_iterations: 30, max_patches: 100000}
s1: {grasps: 500}
s2: {samples: 100, updates: 10}
s3: {trials: 100}
transfer: {fraction: 1.0, trials: 100, architecture_search: true}
