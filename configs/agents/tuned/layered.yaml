# Written by `needle-gym tune-classical --resume runs/20261224-020646 --targets configs/scenario_candidates/layered.yaml,configs/scenario_candidates/lost_needle.yaml,pushed_target --markdown docs/baselines.md --no-progress` at 3a8cd56: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: layered
control_mode: force
scenarios:
- configs/scenario_candidates/layered.yaml
best_classical: pid
upper_bound: pid
controllers:
  pd:
    category: classical
    gains:
      kp: 2.156512283279445
      kd: 0.02553077627042964
    tune_score: 0.9255820315918677
    tune_success_rate: 0.94
    surrogate_score: 0.866740820912344
    oracle_score: 0.7252330018259773
    oracle_success_rate: 0.52
  pid:
    category: classical
    gains:
      kp: 0.6834104674982963
      ki: 6.53376654484904
      kd: 0.048329474953437535
      settle_mm: 0.004892389069675533
    tune_score: 0.9538849248240839
    tune_success_rate: 0.98
    surrogate_score: 0.9035653832123942
    oracle_score: 0.9161807788109795
    oracle_success_rate: 0.9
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
