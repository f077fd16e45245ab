# The benchmark's SAC velocity policies (needle-gym train-queue: models/sac_velocity_seed<i>.zip).
# As configs/train/ppo/shipped_velocity.yaml: a residual on mode_classical with the relative
# features, trained in the image loop on default and the scenarios with headroom, each seed
# for total_timesteps, its best image-loop evaluation (tune seeds) shipped.
# The actor's last layer starts near zero (agents/trainer.py start_as_the_base), so that the
# policy starts as its base: from SB3's own initialisation the first corrections reached 0.95 of
# full scale, and a seed trained so (62,138 steps) never succeeded in an evaluation.
algo: sac
total_timesteps: 55000    # sized for the budget of 20 minutes a seed on 2 cores (each seed's
                          # wall time: models/<name>.json)
n_envs: 2                 # two transitions per gradient step
seed: 0
env:
  scenario: [default, hard, pushed_target]
  env:
    sensing: image
eval_env: null
eval:
  freq: 30000
  episodes: 10
checkpoint:
  freq: 30000
  keep: 2
normalize: true
features: relative
residual: mode_classical
# a correction spans a tenth of the action range (1 mm/s of 10): the task needs the tip at rest
# (below 0.5 mm/s) on the target, and SAC's deterministic corrections carried a bias of -0.14
# to +0.44 of full scale over whole tune episodes (the critic cannot tell such small corrections
# apart near the target), which kept the needle creeping, never at rest: 1/10 in both tune
# evaluations of its first seed on reward version 2, every episode to the time limit. Scaled,
# the same bias is under 0.5 mm/s; the base does the moving.
residual_scale: 0.1
hyperparams:
  learning_starts: 1000
  buffer_size: 200000
  batch_size: 256
  gamma: 0.99
  # plain SAC, its exploration started small (the trainer's start_as_the_base: SAC's usual
  # start, noise of the full action range, undoes the base controller for tens of thousands of
  # steps). Not gSDE: its noise, fixed over a rollout and scaled by unnormalised features,
  # trained corrections of +0.9 whose deterministic mean (+0.3, then -0.1) the critic never
  # saw: 0/10 in every evaluation.
  # The entropy target is lowered from SB3's default (-1 for a 1-D action) and its coefficient
  # starts small: at -1 the coefficient (from 1.0) drove the actor's sampled corrections to the
  # whole range (-0.98 to +0.99 on tune episodes) around a deterministic mean of -0.26 to +0.79,
  # which drowned the base controller (0/10 and 1/10 in the evaluations). At -2 the noise is
  # about 3 % of full scale, near PPO's sampled spread on the same episodes (+-0.14).
  target_entropy: -2.0
  ent_coef: auto_0.01
  policy_kwargs: {net_arch: [64, 64]}
