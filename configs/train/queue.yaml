# The learned agents of the fair benchmark (agents/train_queue.py, `needle-gym train-queue`):
# every entry trained once per training seed, for its config's total_timesteps, and shipped as
# models/<ship>_seed<i>.zip. The budget is steps, not wall time, so that a seed is the same
# whether or not the machine was busy while it trained (and can be trained again from its
# config); each config's steps are sized to about 20 minutes on an idle 2-core machine.
# max_wall_s only guards against a run that hangs: a seed it stops is marked in the journal. Training seed i trains the entry's
# config with seed = i * seed_stride. The journal makes a stopped queue resume; `order: seed`
# trains seed 0 of every entry, then seed 1, ..., so that a queue stopped early holds a few
# seeds of each.
#
# Only velocity control: both scenarios with headroom (hard, pushed_target;
# configs/benchmark/headroom.yaml) are velocity-control scenarios, and no force scenario has
# headroom. Recurrent PPO gets 3 seeds: a headroom scenario (hard) has a moving target. The
# imitation gets 3 as well: it is shown beside the RL agents, never counted among them, and
# its spread over seeds is that of copying one fixed rule.
seeds: 5
seed_stride: 1000
max_wall_s: 3600
order: seed
entries:
  - {config: ppo/shipped_velocity.yaml, ship: ppo_velocity}
  - {config: sac/shipped_velocity.yaml, ship: sac_velocity}
  - {config: recurrent_ppo/shipped_velocity.yaml, ship: recurrent_ppo_velocity, seeds: 3}
  # imitation, its own category (never counted as RL): a network that copies the dwell rule
  - {config: ppo/dagger_velocity.yaml, ship: dagger_velocity, seeds: 3}
