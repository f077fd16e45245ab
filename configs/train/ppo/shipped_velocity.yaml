# The benchmark's PPO velocity policies (needle-gym train-queue trains this file once per
# training seed: models/ppo_velocity_seed<i>.zip; needle-gym train --config this file trains one).
# What is learned: a correction to mode_classical, the classical ladder's pick tuned on this very
# mixture (a residual: the policy starts as that controller), from the relative features (the
# errors the controllers act on, the encoder's, their disagreement). Trained in the image loop,
# not on the surrogate: where the tuned controllers fail, the surrogate scores them far higher
# than the image loop does (docs/baselines.md), so a policy trained on it learns the wrong
# scenario. The mixture is the benchmark's comparison in velocity control: default and the
# scenarios with headroom (configs/benchmark/headroom.yaml). Each seed trains for
# total_timesteps (the queue's budget is steps); its best image-loop evaluation (tune seeds) is
# shipped.
algo: ppo
total_timesteps: 81920    # 40 rollouts, sized for the budget of 20 minutes a seed on 2 cores
                          # (each seed's wall time: models/<name>.json)
n_envs: 2
seed: 0
env:
  scenario: [default, hard, pushed_target]
  env:
    sensing: image
eval_env: null            # the image loop of the same mixture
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
  n_steps: 1024           # per env: 2048 steps a rollout with 2 envs
  batch_size: 256
  gamma: 0.99
  learning_rate: 0.0003
  # small exploration (0.5 mm/s): a needle that jitters is never at rest, and rest at the
  # target is success
  policy_kwargs: {log_std_init: -3.0}
