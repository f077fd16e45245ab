# The shipped PPO velocity policy, models/ppo_velocity.zip (needle-gym train --config this file).
# Residual on PD (the policy learns a correction to the baseline's command), the relative
# features (the errors PD acts on, the encoder's, their disagreement), trained on the surrogate
# sensing over a mixture of the velocity scenarios with headroom and evaluated in the image loop.
# Sized to train in <= 30 minutes of wall time on 2 cores (evaluations included).
algo: ppo
total_timesteps: 500000
n_envs: 2
seed: 0
env:
  scenario: [default, moving_target, misaligned, insert_retract, hard]
  env:
    sensing: surrogate
eval_env: null            # the image loop of the same mixture
eval:
  freq: 125000
  episodes: 10
checkpoint:
  freq: 125000
  keep: 2
normalize: true
features: relative
residual: pd
hyperparams:
  n_steps: 1024           # per env: 2048 steps a rollout with 2 envs
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  # small exploration (0.5 mm/s): a needle that jitters is never at rest, and rest at the
  # target is success; a smaller one (log_std_init -4.5, 0.1 mm/s) did no better on training seeds
  policy_kwargs: {log_std_init: -3.0}
