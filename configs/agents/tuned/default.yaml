# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: default
control_mode: velocity
scenarios:
- default
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 1.7903266131476137
      kd: 0.925596638292661
    tune_score: 0.9458300162635983
    tune_success_rate: 1.0
    surrogate_score: 0.9536315025032701
    oracle_score: 0.9607461315182174
    oracle_success_rate: 0.98
  pid:
    category: classical
    gains:
      kp: 0.3718589817419318
      ki: 1.896087719637259
      kd: 0.87134462622336
      settle_mm: 0.852523523563969
    tune_score: 0.9646223589944212
    tune_success_rate: 1.0
    surrogate_score: 0.964611409578038
    oracle_score: 0.9600943470965408
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 2.094974126937659
      hold_back_mm: 5.7540674273970005
      deadband_mm: 0.12925205243257532
    tune_score: 0.9680529387349966
    tune_success_rate: 1.0
    surrogate_score: 0.9706002533674775
    oracle_score: 0.9664617730741163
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
