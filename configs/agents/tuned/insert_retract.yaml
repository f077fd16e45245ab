# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: insert_retract
control_mode: velocity
scenarios:
- insert_retract
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 1.7903266131476137
      kd: 0.925596638292661
    tune_score: 0.9445879941055341
    tune_success_rate: 1.0
    surrogate_score: 0.9531323007833149
    oracle_score: 0.930574865632543
    oracle_success_rate: 0.92
  pid:
    category: classical
    gains:
      kp: 0.43720966279530205
      ki: 3.4124297349131254
      kd: 0.8417465441682694
      settle_mm: 0.660718940473017
    tune_score: 0.9624548789369086
    tune_success_rate: 1.0
    surrogate_score: 0.9633245641272912
    oracle_score: 0.9597190583901574
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 2.085282704888125
      hold_back_mm: 5.683735231909361
      deadband_mm: 0.18130153316113837
    tune_score: 0.9665039966253052
    tune_success_rate: 1.0
    surrogate_score: 0.9697321705163483
    oracle_score: 0.9650635800667815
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
