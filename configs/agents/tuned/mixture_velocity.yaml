# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: mixture_velocity
control_mode: velocity
scenarios:
- default
- moving_target
- misaligned
- insert_retract
- hard
best_classical: dwell
upper_bound: pd
controllers:
  pd:
    category: classical
    gains:
      kp: 0.5492353560786849
      kd: 0.5492097226446523
    tune_score: 0.7895219877689021
    tune_success_rate: 0.84
    surrogate_score: 0.7744212437215344
    oracle_score: 0.923237003694545
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 0.41670540039191534
      ki: 3.6361202314188104
      kd: 0.7364819644048152
      settle_mm: 0.6272254362721228
    tune_score: 0.725880458663618
    tune_success_rate: 0.7
    surrogate_score: 0.7591249252895897
    oracle_score: 0.8522514502515146
    oracle_success_rate: 0.82
  dwell:
    category: rule
    gains:
      kp: 0.65389864691665
      hold_back_mm: 4.0971973035534
      deadband_mm: 0.5957283236196045
    tune_score: 0.8183520522030436
    tune_success_rate: 0.86
    surrogate_score: 0.8200877952848421
    oracle_score: 0.9199953893298952
    oracle_success_rate: 0.96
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
