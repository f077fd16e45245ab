# The shipped SAC velocity policy, models/sac_velocity.zip (needle-gym train --config this file).
# Residual on PD with the relative features, trained on the surrogate sensing over a mixture of
# the velocity scenarios, evaluated in the image loop; <= 30 minutes of wall time on 2 cores.
algo: sac
total_timesteps: 150000
n_envs: 2                 # two transitions per gradient step
seed: 0
env:
  scenario: [default, moving_target, misaligned, insert_retract, hard]
  env:
    sensing: surrogate
eval_env: null
eval:
  freq: 50000
  episodes: 10
checkpoint:
  freq: 50000
  keep: 2
normalize: true
features: relative
residual: pd
hyperparams:
  learning_starts: 1000
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  # gSDE from a small noise: SAC's usual start (noise of the full action range) undoes PD for
  # the first tens of thousands of steps, and without it the deterministic policy learned to
  # stall short of the target
  use_sde: true
  policy_kwargs: {net_arch: [64, 64], log_std_init: -3.0}   # a quarter of the default's cost
