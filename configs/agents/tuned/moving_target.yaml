# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: moving_target
control_mode: velocity
scenarios:
- moving_target
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 0.41808812699211373
      kd: 0.16892007673076107
    tune_score: 0.8759091712027615
    tune_success_rate: 0.9
    surrogate_score: 0.9007122039682867
    oracle_score: 0.8907462092327597
    oracle_success_rate: 0.92
  pid:
    category: classical
    gains:
      kp: 0.8390130282580222
      ki: 0.00500806590511782
      kd: 0.7292757618134785
      settle_mm: 0.9815879141073347
    tune_score: 0.8773053473078098
    tune_success_rate: 0.88
    surrogate_score: 0.9308329782611389
    oracle_score: 0.8487180347554351
    oracle_success_rate: 0.86
  dwell:
    category: rule
    gains:
      kp: 0.25174174040839703
      hold_back_mm: 1.3492989728796765
      deadband_mm: 0.36976082040850783
    tune_score: 0.935555018180127
    tune_success_rate: 1.0
    surrogate_score: 0.9525447963079932
    oracle_score: 0.937975384477349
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
