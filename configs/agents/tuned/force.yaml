# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: force
control_mode: force
scenarios:
- force
best_classical: pd
upper_bound: pid
controllers:
  pd:
    category: classical
    gains:
      kp: 1.4989243836857409
      kd: 0.020615865579449305
    tune_score: 0.96452585818171
    tune_success_rate: 1.0
    surrogate_score: 0.9025382744215018
    oracle_score: 0.9105114979262443
    oracle_success_rate: 0.88
  pid:
    category: classical
    gains:
      kp: 0.3486602907417368
      ki: 4.2291503972488
      kd: 0.10277046994341726
      settle_mm: 0.20538694991362103
    tune_score: 0.9638869314869661
    tune_success_rate: 1.0
    surrogate_score: 0.8984327396016202
    oracle_score: 0.9689013737802739
    oracle_success_rate: 1.0
budget:
  trials: 40
  episodes_per_scenario: 16
  search_block: 1
  sampler_seed: 0
  rescore_top: 3
  rescore_episodes: 50
  rescore_block: 2
  oracle_episodes: 50
  sampler: optuna TPESampler
config_sha256: da3fe5ee0d45f907cd536e9ad426d9922a31f11cda3312579d3d59ed7026cf76
run_dir: runs/20261223-231407
stamp:
  command: needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force
    --markdown docs/baselines.md --no-progress
  code_version: 1fb762a
  machine: x86_64, 2 cores, Linux 7.3.0-fc-v793, Python 3.11.7
  date: 2026-12-24 03:13 UTC
