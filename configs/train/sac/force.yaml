# SAC on the `force` scenario (needle-gym train --algo sac --scenario force; agents/sb3.py).
# Force control; hyperparameters as sac/default.yaml until tuned.
algo: sac
total_timesteps: 100000
n_envs: 1
seed: 0
env:                      # gym.make("NeedleInsert-v0", **env)
  scenario: force           # control_mode: force (from the scenario)
eval_env: null            # null: the image loop of `env` (drops a `sensing` key)
eval:
  freq: 10000             # steps, all envs together; and once at the end
  episodes: 10            # on seeds seed + 10,000 + i (training range, the same each time)
checkpoint:
  freq: 10000             # with the replay buffer (tens of MB at 200,000 transitions)
  keep: 2
normalize: false
hyperparams:
  learning_starts: 2000
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
