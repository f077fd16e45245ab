# The shipped SAC force policy, models/sac_force.zip (needle-gym train --config this file).
# Residual on PD with the relative features, trained on the surrogate sensing over the force-control
# scenarios (force, stiff), evaluated in the image loop; <= 30 minutes of wall time on 2 cores.
algo: sac
total_timesteps: 120000
n_envs: 2                 # two transitions per gradient step
seed: 0
env:
  scenario: [force, stiff]
  env:
    sensing: surrogate
eval_env: null
eval:
  freq: 40000
  episodes: 10
checkpoint:
  freq: 40000
  keep: 2
normalize: true
features: relative
residual: pd
hyperparams:
  learning_starts: 1000
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  target_entropy: -2.0    # less exploration noise than SAC's -1 for one action
  policy_kwargs: {net_arch: [64, 64]}   # a quarter of the default's cost per update
