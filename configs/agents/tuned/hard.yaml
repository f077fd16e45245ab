# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: hard
control_mode: velocity
scenarios:
- hard
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 0.6226678241506559
      kd: 0.7791471498013651
    tune_score: 0.6817704815808794
    tune_success_rate: 0.68
    surrogate_score: 0.6095578725527171
    oracle_score: 0.8876719585422894
    oracle_success_rate: 0.92
  pid:
    category: classical
    gains:
      kp: 0.26489129882872947
      ki: 3.351549658982276
      kd: 0.41773213991132885
      settle_mm: 0.7115339297289959
    tune_score: 0.3565807970987775
    tune_success_rate: 0.34
    surrogate_score: 0.42639620029164177
    oracle_score: 0.7146104887077785
    oracle_success_rate: 0.64
  dwell:
    category: rule
    gains:
      kp: 0.26374356219534045
      hold_back_mm: 5.974388708167064
      deadband_mm: 0.4669483375490764
    tune_score: 0.7137406067413592
    tune_success_rate: 0.74
    surrogate_score: 0.6537388358341388
    oracle_score: 0.9315688527927475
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
