"""The benchmark users run: agents in scenarios, seeded episodes, records, figures with intervals.

    from needle_gym.benchmark import evaluate, summarize_records

    records = evaluate("pd", "moving_target", episodes=20, backend="processes")
    summarize_records(records)["success_rate"]

- :func:`evaluate`: one agent in one scenario, one :class:`EpisodeRecord` per episode, on a
  backend (serial, processes, Ray: :mod:`.backends`); :func:`records_digest` checks that two runs
  gave the same records.
- :func:`run_benchmark` and :func:`write_report`: scenarios x agents, journaled so that a stopped
  run resumes (:mod:`.journal`), and its run folder (report.md, results.json, records.csv, plots).
- :func:`summarize_records` and :func:`compare_agents`: figures with intervals and paired
  comparisons (:mod:`.statistics`: Wilson, bootstrap, IQM, probability of improvement).
- :func:`run_sweep`: the robustness sweep, breaking points per perturbation axis
  (:mod:`.robustness`).
- :func:`measure_speed`: the env's steps per second (:mod:`.speed`).
"""

from __future__ import annotations

from needle_gym.benchmark.jobs import EpisodeRecord, records_digest
from needle_gym.benchmark.report import BenchmarkResult, run_benchmark, write_report
from needle_gym.benchmark.robustness import run_sweep
from needle_gym.benchmark.runner import evaluate
from needle_gym.benchmark.speed import measure_speed
from needle_gym.benchmark.summary import compare_agents, summarize_records

__all__ = [
    "BenchmarkResult",
    "EpisodeRecord",
    "compare_agents",
    "evaluate",
    "measure_speed",
    "records_digest",
    "run_benchmark",
    "run_sweep",
    "summarize_records",
    "write_report",
]
