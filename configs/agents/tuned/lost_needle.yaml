# Written by `needle-gym tune-classical --resume runs/20261224-020646 --targets configs/scenario_candidates/layered.yaml,configs/scenario_candidates/lost_needle.yaml,pushed_target --markdown docs/baselines.md --no-progress` at 3a8cd56: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: lost_needle
control_mode: velocity
scenarios:
- configs/scenario_candidates/lost_needle.yaml
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 4.154949751257807
      kd: 0.7496661228389786
    tune_score: 0.9594344404972915
    tune_success_rate: 1.0
    surrogate_score: 0.965159337622822
    oracle_score: 0.8722670583922255
    oracle_success_rate: 0.8
  pid:
    category: classical
    gains:
      kp: 1.7903266131476137
      ki: 3.702386553170644
      kd: 0.07103605819788694
      settle_mm: 0.08712929970154071
    tune_score: 0.9620715505163766
    tune_success_rate: 1.0
    surrogate_score: 0.9646333936947633
    oracle_score: 0.9604856871911687
    oracle_success_rate: 0.98
  dwell:
    category: rule
    gains:
      kp: 5.841605901271495
      hold_back_mm: 5.787048581392402
      deadband_mm: 0.17294526475749128
    tune_score: 0.9699361936932488
    tune_success_rate: 1.0
    surrogate_score: 0.9687014522816064
    oracle_score: 0.9671364913567655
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
run_dir: runs/20261224-020646
stamp:
  command: needle-gym tune-classical --resume runs/20261224-020646 --targets configs/scenario_candidates/layered.yaml,configs/scenario_candidates/lost_needle.yaml,pushed_target
    --markdown docs/baselines.md --no-progress
  code_version: 3a8cd56
  machine: x86_64, 2 cores, Linux 7.3.0-fc-v793, Python 3.11.7
  date: 2026-12-24 03:13 UTC
