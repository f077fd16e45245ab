# The learned agents of the fair benchmark (agents/train_queue.py, `needle-gym train-queue`):
# every entry trained once per training seed, each seed stopped at max_wall_s of wall time at
# the latest, and shipped as models/<ship>_seed<i>.zip. Training seed i trains the entry's
# config with seed = i * seed_stride. The journal makes a stopped queue resume; `order: seed`
# trains seed 0 of every entry, then seed 1, ..., so that a queue stopped early holds a few
# seeds of each.
#
# Only velocity control: both scenarios with headroom (hard, pushed_target;
# configs/benchmark/headroom.yaml) are velocity-control scenarios, and no force scenario has
# headroom. Recurrent PPO gets 3 seeds: a headroom scenario (hard) has a moving target.
seeds: 5
seed_stride: 1000
max_wall_s: 1200
order: seed
entries:
  - {config: ppo/shipped_velocity.yaml, ship: ppo_velocity}
  - {config: sac/shipped_velocity.yaml, ship: sac_velocity}
  - {config: recurrent_ppo/shipped_velocity.yaml, ship: recurrent_ppo_velocity, seeds: 3}
  # imitation, its own category (never counted as RL): a network that copies the dwell rule
  - {config: ppo/dagger_velocity.yaml, ship: dagger_velocity}
