# Walker-2D on one GPU: experts of 8M PPO steps each, 300 learner iterations of 128 x 250
# steps (32 000 steps; spec 25 000) per run, one seed. About 1.5 GPU hours (measured: the
# experts 444 s on an H200, 382 s and 398 s on an H100; a learner iteration 5.4 s on an
# H100); resumable between units and every 10 learner iterations, so it runs in 10-minute
# pieces (benchmarks/gpu_run.sh walker) as long as one expert fits in one piece.
defaults:
  - imitation_walker
  - _self_
horizon: 250              # 2 s [choice, GPU budget]; spec choice 1000
iterations: 300
learner:
  num_envs: 128
  minibatches: 32
expert:
  timesteps: 8000000
  episode_length: 1000
  eval_envs: 128
  num_envs: 2048
  batch_size: 1024
  minibatches: 16
  unroll: 10
  updates_per_batch: 4
  evals: 8
  episodes_per_skill: 50
eval:
  episodes: 100
