# PILQR vs LQR-FLM vs PI2 (dissertation ch. 6): default scale (minutes on two CPU cores).
# Paper scale (20 x 20 episodes per condition, 3 seeds): --config-name pilqr_paper
# Groups (each maps onto one library config object; select with group=option, override
# a key with group.key=value):
#   task       perceptjax.envs.TaskConfig                 gripper_pusher | reacher | door_opening | point_mass
#   local      perceptjax.control.PILQRConfig             default
#   prior      perceptjax.control.PriorConfig             cpu | spec
#   mdgps      perceptjax.control.MDGPSConfig or null     default | door (null: local policies only)
#   baselines  perceptjax.learning.baselines.BaselineSweep  none | reacher | reacher_paper
defaults:
  - task: gripper_pusher
  - local: default
  - prior: cpu
  - mdgps: null
  - baselines: none
  - _self_
algorithms: [pilqr, lqr_flm, pi2]
iterations: 15
samples: 20                 # episodes per condition per iteration (spec: 20)
pi2_sample_multiplier: 1    # A.1.4: PI2 with 10x samples
# Initial exploration std (normalised actions). [choice] The spec suggests 0.5; on this
# pusher (constant goal weight, single replay, 15 x 20 episodes, conditions 0 / 2, one
# seed) 0.5 gave PILQR 0.241 / 0.562 m and
# 0.2 gave 0.068 / 0.046 m (LQR-FLM 0.170 / 0.419, PI2 0.112 / 0.284); seed=1: PILQR
# 0.053 / 0.182, LQR-FLM 0.099 / 0.149, PI2 0.131 / 0.431.
sigma0: 0.2
# perceptjax.control.pilqr_study.InitialPolicy: zero = N(0, sigma0^2 I) (spec 3.9); pd = the
# public GPS code's PD controller holding the start configuration, noise std sigma0.
init:
  kind: zero
  pos_gain: 10.0
  vel_gain: 0.1
seeds: 1
seed: 0
test_episodes: 300          # MDGPS network evaluation on random starts (spec: reacher 300, door 100)
devices: 0              # devices the batch is split over (0: every visible one)
compilation_cache: true
progress: true
