# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: dropout
control_mode: velocity
scenarios:
- dropout
best_classical: dwell
upper_bound: pd
controllers:
  pd:
    category: classical
    gains:
      kp: 2.0192462782916696
      kd: 0.5448831829968969
    tune_score: 0.9512276400994483
    tune_success_rate: 1.0
    surrogate_score: 0.9578903775815086
    oracle_score: 0.9690376062416151
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 0.2681462508438993
      ki: 3.330479382191752
      kd: 0.7781567509498505
      settle_mm: 0.8700121482468192
    tune_score: 0.9634795461415535
    tune_success_rate: 1.0
    surrogate_score: 0.9651305244385555
    oracle_score: 0.9545573207740987
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 7.031913121681315
      hold_back_mm: 5.437951954376932
      deadband_mm: 0.2196280896662542
    tune_score: 0.9680436086550526
    tune_success_rate: 1.0
    surrogate_score: 0.9716809586888293
    oracle_score: 0.9666029074483181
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
