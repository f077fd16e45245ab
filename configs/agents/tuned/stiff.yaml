# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: stiff
control_mode: force
scenarios:
- stiff
best_classical: pd
upper_bound: pd
controllers:
  pd:
    category: classical
    gains:
      kp: 2.5406545924951973
      kd: 0.045180916600905924
    tune_score: 0.9652411273422817
    tune_success_rate: 1.0
    surrogate_score: 0.9682311008682288
    oracle_score: 0.9663132996100886
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 0.7118185036910716
      ki: 4.110486881177826
      kd: 0.08583871461545707
      settle_mm: 0.08384906879542393
    tune_score: 0.9605549632444004
    tune_success_rate: 1.0
    surrogate_score: 0.9646863385872002
    oracle_score: 0.9594947439707042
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
