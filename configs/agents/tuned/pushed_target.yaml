# Written by `needle-gym tune-classical --resume runs/20261224-020646 --targets configs/scenario_candidates/layered.yaml,configs/scenario_candidates/lost_needle.yaml,pushed_target --markdown docs/baselines.md --no-progress` at 3a8cd56: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: pushed_target
control_mode: velocity
scenarios:
- pushed_target
best_classical: dwell
upper_bound: pd
controllers:
  pd:
    category: classical
    gains:
      kp: 0.36369722927004516
      kd: 0.6525863389776855
    tune_score: 0.3445406974137708
    tune_success_rate: 0.18
    surrogate_score: 0.9454408242244423
    oracle_score: 0.9143449593004097
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 1.6748913598497648
      ki: 2.860757465489678
      kd: 0.6027633760716439
      settle_mm: 0.5448831829968969
    tune_score: 0.06697746677006505
    tune_success_rate: 0.06
    surrogate_score: 0.0
    oracle_score: 0.0
    oracle_success_rate: 0.0
  dwell:
    category: rule
    gains:
      kp: 0.9442282774842335
      hold_back_mm: 4.7503502284959875
      deadband_mm: 0.31733695185174265
    tune_score: 0.6559723174046229
    tune_success_rate: 0.62
    surrogate_score: 0.8580617148893553
    oracle_score: 0.7933735636201839
    oracle_success_rate: 0.8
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
run_dir: runs/20261224-020646
stamp:
  command: needle-gym tune-classical --resume runs/20261224-020646 --targets configs/scenario_candidates/layered.yaml,configs/scenario_candidates/lost_needle.yaml,pushed_target
    --markdown docs/baselines.md --no-progress
  code_version: 3a8cd56
  machine: x86_64, 2 cores, Linux 7.3.0-fc-v793, Python 3.11.7
  date: 2026-12-24 03:13 UTC
