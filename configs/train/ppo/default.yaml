# PPO on the `default` scenario (needle-gym train --algo ppo; agents/sb3.py).
# Hyperparameters as configs/train/ppo.yaml; not tuned further.
algo: ppo
total_timesteps: 200000
n_envs: 2                 # one process each (2 cores here)
seed: 0
env:                      # gym.make("NeedleInsert-v0", **env)
  scenario: default
eval_env: null            # null: the image loop of `env` (drops a `sensing` key)
eval:
  freq: 20000             # steps, all envs together; and once at the end
  episodes: 10            # on seeds seed + 10,000 + i (training range, the same each time)
checkpoint:
  freq: 20000
  keep: 2
normalize: false          # true: VecNormalize (its statistics are saved with the policy)
hyperparams:
  n_steps: 1024           # per env: 2048 steps a rollout with 2 envs
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  ent_coef: 0.0
