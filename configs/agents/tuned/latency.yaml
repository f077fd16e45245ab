# Written by `needle-gym tune-classical --resume runs/20261223-231407 --targets default,force,moving_target,misaligned,latency,dropout,stiff,steep,insert_retract,hard,mixture_velocity,mixture_force --markdown docs/baselines.md --no-progress` at 1fb762a: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: latency
control_mode: velocity
scenarios:
- latency
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 1.622952171743653
      kd: 0.5593658499058873
    tune_score: 0.9466408474274256
    tune_success_rate: 1.0
    surrogate_score: 0.9554182138039048
    oracle_score: 0.9653831873841476
    oracle_success_rate: 1.0
  pid:
    category: classical
    gains:
      kp: 0.265239809956881
      ki: 3.639437191725987
      kd: 0.7770074740372868
      settle_mm: 0.9963365670900174
    tune_score: 0.9621629270976294
    tune_success_rate: 1.0
    surrogate_score: 0.9624980240690015
    oracle_score: 0.9536783902944141
    oracle_success_rate: 1.0
  dwell:
    category: rule
    gains:
      kp: 2.542068015852077
      hold_back_mm: 5.7123578215439235
      deadband_mm: 0.21308030345548276
    tune_score: 0.9678091858918946
    tune_success_rate: 1.0
    surrogate_score: 0.9705472567370779
    oracle_score: 0.9666768575050143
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
