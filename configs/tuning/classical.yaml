# The classical baseline ladder and the one search that tunes it (agents/gain_search.py,
# `needle-gym tune-classical`). Every controller gets the same budget on the same tune seeds:
#  1. a seeded Optuna TPE search of `trials` candidates, each scored on `episodes_per_scenario`
#     surrogate-sensing episodes per scenario of the target (tune block `block`);
#  2. the best `top` candidates re-scored in the image loop on `episodes` tune episodes in all
#     (spread evenly over the target's scenarios, tune block `block`): the best of them is the
#     tuned controller;
#  3. that controller scored again with oracle sensing on the same episodes: the upper bound's
#     pick.
# The score is the benchmark's normalised score (0.5 success + 0.5 accuracy), averaged.
search:
  trials: 40
  episodes_per_scenario: 16
  block: 1
  sampler_seed: 0
rescore:
  top: 3
  episodes: 50
  block: 2
oracle:
  episodes: 50
  block: 2

# Ranges in physical units; `log: true` searches the logarithm. limit (the full-scale action)
# is the env's, never tuned.
controllers:
  pd:
    category: classical
    space:
      velocity:
        kp: {low: 0.25, high: 8.0, log: true}
        kd: {low: 0.0, high: 1.0}
      force:
        kp: {low: 0.1, high: 8.0, log: true}
        kd: {low: 0.0, high: 0.3}
  pid:
    category: classical
    space:
      velocity:
        kp: {low: 0.25, high: 8.0, log: true}
        ki: {low: 0.0, high: 4.0}
        kd: {low: 0.0, high: 1.0}
        settle_mm: {low: 0.0, high: 1.0}
      force:
        kp: {low: 0.1, high: 8.0, log: true}
        ki: {low: 0.0, high: 8.0}
        kd: {low: 0.0, high: 0.3}
        settle_mm: {low: 0.0, high: 1.0}
  dwell:
    category: rule
    space:
      velocity:
        kp: {low: 0.25, high: 8.0, log: true}
        hold_back_mm: {low: 0.0, high: 6.0}
        deadband_mm: {low: 0.0, high: 0.6}

# What is tuned: every shipped scenario, and per control mode the mixture the learned agents of
# that mode train on (the scenario lists of configs/train/*/shipped_<mode>.yaml; a test keeps
# them equal). In velocity control that is default and the scenarios with headroom
# (configs/benchmark/headroom.yaml); no force scenario has headroom, so the force mixture is
# the one the earlier force policies trained on.
targets:
  scenarios: all
  mixtures:
    mixture_velocity: [default, hard, pushed_target]
    mixture_force: [force, stiff]
