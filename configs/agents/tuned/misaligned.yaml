# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: misaligned
control_mode: velocity
scenarios:
- misaligned
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 6.261152177837026
      kd: 0.22969735213387985
    tune_score: 0.7500197512365464
    tune_success_rate: 0.78
    surrogate_score: 0.9067855669327212
    oracle_score: 0.531495916650853
    oracle_success_rate: 0.12
  pid:
    category: classical
    gains:
      kp: 1.2835598883560657
      ki: 1.7957540160392336
      kd: 0.4961432834147158
      settle_mm: 0.9636815910542709
    tune_score: 0.7470884099611755
    tune_success_rate: 0.78
    surrogate_score: 0.9017381724937192
    oracle_score: 0.9669067862189703
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 6.406114633609693
      hold_back_mm: 0.17768720838758723
      deadband_mm: 0.1511661058232145
    tune_score: 0.7563555351884869
    tune_success_rate: 0.78
    surrogate_score: 0.9124834210196349
    oracle_score: 0.971118839485929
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
