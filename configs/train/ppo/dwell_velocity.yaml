# PPO residual on the dwell baseline (agents/dwell.py) for moving targets (needle-gym train
# --config this file): the policy learns corrections to a controller that already waits where a
# breathing target dwells, with the motion features, on the surrogate over moving_target and
# hard (the breathing plus misalignment, latency and dropout), evaluated in the image loop.
algo: ppo
total_timesteps: 200000
n_envs: 2
seed: 0
env:
  scenario: [moving_target, hard]
  env:
    sensing: surrogate
eval_env: null            # the image loop of the same mixture
eval:
  freq: 50000
  episodes: 10
checkpoint:
  freq: 50000
  keep: 2
normalize: true
features: motion
residual: dwell
hyperparams:
  n_steps: 1024
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  policy_kwargs: {log_std_init: -3.0}
