# PPO warm-started by imitating the dwell rule (needle-gym train --config this file): DAgger on
# the training envs first (agents/imitation.py: the rule's actions from the motion features,
# 4 rounds of 25,000 steps, the rule driving all of the first and none of the last), then PPO
# from there with a small step size, so that RL refines the rule's behaviour instead of
# searching for it. Trained on the surrogate over the velocity scenarios with headroom,
# evaluated in the image loop.
algo: ppo
total_timesteps: 200000
n_envs: 2
seed: 0
env:
  scenario: [default, moving_target, misaligned, insert_retract, hard]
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
imitate:
  expert: dwell
  rounds: 4
  steps: 25000
  epochs: 10
hyperparams:
  n_steps: 1024
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0001   # refine the imitated policy, do not unlearn it
  policy_kwargs: {log_std_init: -3.0}
