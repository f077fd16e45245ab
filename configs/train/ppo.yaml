# PPO on NeedleInsert-v0 (agents/sb3.py, scripts/train.py).
algo: ppo
total_timesteps: 200000
n_envs: 2                 # one process each (2 cores here)
seed: 0
env:
  medium: gelatin
  control_mode: velocity
hyperparams:
  n_steps: 1024           # per env: 2048 steps a rollout with 2 envs
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  ent_coef: 0.0
eval:                     # in the image loop of `env`, on training-range seeds (seed + 10,000 + i)
  freq: 20000
  episodes: 5
