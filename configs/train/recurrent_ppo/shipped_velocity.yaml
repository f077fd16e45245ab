# The benchmark's recurrent PPO velocity policies (sb3-contrib RecurrentPPO, an LSTM policy; the
# contrib extra; needle-gym train-queue: models/recurrent_ppo_velocity_seed<i>.zip). A headroom
# scenario has a moving target (hard): an LSTM can keep what a breath looked like and where the
# needle was before the image lost it, which the relative features alone cannot. Otherwise as
# configs/train/ppo/shipped_velocity.yaml: a residual on mode_classical, trained in the image
# loop on default and the scenarios with headroom, for total_timesteps.
algo: recurrent_ppo
total_timesteps: 49152    # 48 rollouts: fewer steps than PPO for the same budget (the LSTM is
                          # slower); each seed's wall time: models/<name>.json
n_envs: 2
seed: 0
policy: MlpLstmPolicy
env:
  scenario: [default, hard, pushed_target]
  env:
    sensing: image
eval_env: null
eval:
  freq: 40000
  episodes: 10
checkpoint:
  freq: 40000
  keep: 2
normalize: true
features: relative
residual: mode_classical
hyperparams:
  n_steps: 512            # per env: 1024 steps a rollout with 2 envs
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  policy_kwargs: {log_std_init: -3.0, lstm_hidden_size: 64, net_arch: [64]}
