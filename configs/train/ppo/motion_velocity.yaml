# PPO for moving targets (needle-gym train --config this file): residual on PD with the
# `motion` features (agents/features.py: where a breathing target dwells, from the episode's
# history), on the surrogate over moving_target and hard, evaluated in the image loop.
# A breathing target is still only at the ends of its travel; PD chases it and is never at
# rest on it. A hand-written rule that parks the tip at the end of the travel with the smaller
# lateral offset succeeded in 28 of 30 surrogate moving_target episodes (PD 14): the features
# are what that rule needs, the policy learns when and how to use them.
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
residual: pd
hyperparams:
  n_steps: 1024
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  policy_kwargs: {log_std_init: -3.0}
