# SAC on NeedleInsert-v0 (agents/sb3.py, scripts/train.py).
algo: sac
total_timesteps: 100000
n_envs: 1
seed: 0
env:
  medium: gelatin
  control_mode: velocity
hyperparams:
  learning_starts: 2000
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
eval:                     # in the image loop of `env`, on training-range seeds (seed + 10,000 + i)
  freq: 10000
  episodes: 5
