# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: steep
control_mode: velocity
scenarios:
- steep
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 1.1294549703254002
      kd: 0.5939865937099923
    tune_score: 0.9230472077104872
    tune_success_rate: 1.0
    surrogate_score: 0.9302135595315157
    oracle_score: 0.956720188395701
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 0.996336335059988
      ki: 3.5335285526003783
      kd: 0.09346824580373504
      settle_mm: 0.17036752987813042
    tune_score: 0.9649927706664729
    tune_success_rate: 1.0
    surrogate_score: 0.9106718348730183
    oracle_score: 0.9660513015754043
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 2.1233539553587777
      hold_back_mm: 5.957896623100256
      deadband_mm: 0.13059087263085978
    tune_score: 0.9650011848653673
    tune_success_rate: 1.0
    surrogate_score: 0.9646792836148163
    oracle_score: 0.9674442854053538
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
