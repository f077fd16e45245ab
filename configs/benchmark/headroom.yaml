# Written by `needle-gym headroom runs/headroom-test/20261224-020456 runs/headroom-test/20261224-025913 --write --markdown docs/baselines.md` at 7dbb79c from a test-split run of best_classical and
# upper_bound (needle_gym/benchmark/headroom.py). Measured once: do not edit by hand.
rule:
  best_classical_at_most: 0.85
  upper_bound_at_least: 0.95
scenarios:
  default:
    best_classical: dwell (rule)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  force:
    best_classical: pd (classical)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: pid (classical)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  moving_target:
    best_classical: dwell (rule)
    best_classical_success: 0.96
    best_classical_success_ci95:
    - 0.9016292856411208
    - 0.9843366960084523
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  misaligned:
    best_classical: dwell (rule)
    best_classical_success: 0.87
    best_classical_success_ci95:
    - 0.7901964855992357
    - 0.9224283257275948
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  latency:
    best_classical: dwell (rule)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  dropout:
    best_classical: dwell (rule)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: pd (classical)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  stiff:
    best_classical: pd (classical)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: pd (classical)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  steep:
    best_classical: dwell (rule)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  insert_retract:
    best_classical: dwell (rule)
    best_classical_success: 1.0
    best_classical_success_ci95:
    - 0.9630065017930143
    - 1.0
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: false
  hard:
    best_classical: dwell (rule)
    best_classical_success: 0.79
    best_classical_success_ci95:
    - 0.7002003116591013
    - 0.858343459380847
    upper_bound: dwell (rule)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: true
  pushed_target:
    best_classical: dwell (rule)
    best_classical_success: 0.61
    best_classical_success_ci95:
    - 0.5120301704584073
    - 0.6998312599360558
    upper_bound: pd (classical)
    upper_bound_success: 1.0
    upper_bound_success_ci95:
    - 0.9630065017930143
    - 1.0
    episodes: 100
    headroom: true
headroom:
- hard
- pushed_target
retired:
- force
- moving_target
- misaligned
- latency
- dropout
- stiff
- steep
- insert_retract
records_digest:
- 38a59c484fb02a8b4637fa66bc388fd649b2efc36506b4fe5be96c309962deaa
- c115150c8f4a7ac7073ba66b6b08316da78fb93a1c7a242955ca6f07acc83b03
scenario_versions:
  default: 1
  force: 1
  moving_target: 1
  misaligned: 1
  latency: 1
  dropout: 1
  stiff: 1
  steep: 1
  insert_retract: 1
  hard: 1
  pushed_target: 1
run_dirs:
- runs/headroom-test/20261224-020456
- runs/headroom-test/20261224-025913
stamp:
  command: needle-gym headroom runs/headroom-test/20261224-020456 runs/headroom-test/20261224-025913 --write
    --markdown docs/baselines.md
  code_version: 7dbb79c
  machine: x86_64, 2 cores, Linux 7.3.0-fc-v793, Python 3.11.7
  date: 2026-12-24 03:13 UTC
