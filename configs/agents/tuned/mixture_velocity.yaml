# Written by `needle-gym tune-classical --resume runs/20261224-031601 --markdown docs/baselines.md --no-progress` at 36c325f: the
# classical ladder's gains tuned on the tune split (agents/gain_search.py).
# Do not edit by hand: rerun the command.
target: mixture_velocity
control_mode: velocity
scenarios:
- default
- hard
- pushed_target
best_classical: dwell
upper_bound: dwell
controllers:
  pd:
    category: classical
    gains:
      kp: 0.26002102467903077
      kd: 0.22426059255822822
    tune_score: 0.5755151579998724
    tune_success_rate: 0.5098039215686274
    surrogate_score: 0.8447111378370785
    oracle_score: 0.8581863506150443
    oracle_success_rate: 0.9019607843137255
  pid:
    category: classical
    gains:
      kp: 0.40194789447583373
      ki: 3.199644727661518
      kd: 0.652986375848318
      settle_mm: 0.7326987605969665
    tune_score: 0.4585913373462033
    tune_success_rate: 0.45098039215686275
    surrogate_score: 0.4454244205493179
    oracle_score: 0.5137402254231063
    oracle_success_rate: 0.47058823529411764
  dwell:
    category: rule
    gains:
      kp: 0.9442282774842335
      hold_back_mm: 4.7503502284959875
      deadband_mm: 0.31733695185174265
    tune_score: 0.7765486673354414
    tune_success_rate: 0.803921568627451
    surrogate_score: 0.7823598259622869
    oracle_score: 0.9072964467808579
    oracle_success_rate: 0.9411764705882353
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
config_sha256: 3525d68c127354850ca68635d281e852b9504f6bd95aa5c645e85545bba73787
run_dir: runs/20261224-031601
stamp:
  command: needle-gym tune-classical --resume runs/20261224-031601 --markdown docs/baselines.md --no-progress
  code_version: 36c325f
  machine: x86_64, 2 cores, Linux 7.3.0-fc-v793, Python 3.11.7
  date: 2026-12-24 03:35 UTC
