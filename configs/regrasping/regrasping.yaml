# Self-supervised tactile regrasping (dissertation ch. 5): default scale (minutes on CPU).
# Paper scale, 3 seeds: python experiments/regrasping.py --config-name regrasping_paper
# Each block maps onto one config object of perceptjax.learning.regrasp_study; override a
# key as e.g. `s2.epsilon=1.0` or `scene.cylinder.grip_torque=1.2`.
seeds: [0]
objects: [cylinder, box, ball]
scene:
  shake_repeats: 1          # spec: 3 (8.1 s); the grips below are calibrated for 1
  threads: 2
  chunk: 64
  cylinder: {grip_torque: 1.0, friction: 0.8, mass_scale: 1.0}
  box: {grip_torque: 0.6, friction: 0.7, mass_scale: 1.0}
  ball: {grip_torque: 0.4, friction: 0.7, mass_scale: 1.0}
  novel: {grip_torque: 0.6, friction: 0.7, mass_scale: 1.0}
features:
  num_atoms: 100
  sparsity: 4
  ksvd_iterations: 10       # spec: 30
  max_patches: 20000        # spec: 1e5
  pca_components: 5
s1: {grasps: 150, folds: 5}       # spec: 500 grasps
s2: {samples: 40, updates: 6, epsilon: 0.5, max_regrasps: 3, batch: 32}   # spec: 100, ≤ 10
s3: {trials: 40, max_regrasps: 3}  # spec: 100
transfer: {fraction: 0.1, pca_components: 20, hidden: 20, trials: 40, architecture_search: false}
sensor_noise: 0.02
compilation_cache: true
progress: true
