# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: mixture_force
control_mode: force
scenarios:
- force
- stiff
best_classical: pid
upper_bound: pid
controllers:
  pd:
    category: classical
    gains:
      kp: 1.7259784649982512
      kd: 0.00470647932567406
    tune_score: 0.956981532124486
    tune_success_rate: 1.0
    surrogate_score: 0.929757267030354
    oracle_score: 0.897805701172954
    oracle_success_rate: 0.86
  pid:
    category: classical
    gains:
      kp: 0.3915426851715892
      ki: 5.47672015193773
      kd: 0.08849191604680996
      settle_mm: 0.19572475270807527
    tune_score: 0.9633702472470793
    tune_success_rate: 1.0
    surrogate_score: 0.9322093757931686
    oracle_score: 0.9671800138108857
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
