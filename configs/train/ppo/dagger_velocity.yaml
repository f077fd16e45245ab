# The benchmark's imitation in velocity control (needle-gym train-queue: models/
# dagger_velocity_seed<i>.zip): a PPO network that imitates the dwell rule (agents/imitation.py:
# DAgger on the surrogate over default and the velocity scenarios with headroom, 4 rounds of
# 25,000 steps, the motion features), then two PPO rollouts of 1,024 steps; the run keeps the
# better of its two image-loop evaluations (before and after them). RL is kept this short
# because longer PPO on the surrogate (imitate_velocity.yaml: the same warm start, then 200,000
# PPO steps) made the imitated policy worse in the image loop while its training return rose:
# the surrogate rewards what the image loop does not. Imitation, never counted as RL.
algo: ppo
total_timesteps: 2048
n_envs: 1
seed: 0
env:
  scenario: [default, hard, pushed_target]
  env:
    sensing: surrogate
eval_env: null            # the image loop of the same mixture
eval:
  freq: 0                 # after the imitation and at the end
  episodes: 10
checkpoint:
  freq: 0
  keep: 1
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
  learning_rate: 0.0001
  policy_kwargs: {log_std_init: -3.0}
