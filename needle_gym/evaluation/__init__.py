"""Evaluation: what users call from Python to run, measure and summarize the environment.

- :mod:`.episodes`: seeded episodes of an agent (:func:`run_episodes`), :class:`EpisodeLog`,
  :func:`summarize` and the benchmark's report.
- :mod:`.speed`: the env's steps per second, single and vectorized (:func:`measure_speed`).
- :mod:`.tracking`: the paper's Kalman tracking study, Q/R tuning (:func:`tracking_study`).
- :mod:`.insertion`: one insertion and retraction without the image loop (:func:`simulate`).
- :mod:`.plots`: the reports' figures (imported on its own: it loads matplotlib).

Every function takes plain arguments; the ``needle-gym`` subcommands (:mod:`needle_gym.commands`)
are thin command lines over them::

    from needle_gym.evaluation import make_agent, run_episodes, summarize_by_medium

    logs = run_episodes(make_agent("pd", "velocity"), media=("gelatin",), episodes=4)
    summarize_by_medium(logs)["gelatin"]["success_rate"]
"""

from __future__ import annotations

from needle_gym.evaluation.episodes import (
    METRICS,
    EpisodeLog,
    benchmark_report,
    episode_seed,
    make_agent,
    run_episode,
    run_episodes,
    summarize,
    summarize_by_medium,
)
from needle_gym.evaluation.insertion import (
    InsertionRun,
    simulate,
    target_depth_mm,
    trajectory_summary,
)
from needle_gym.evaluation.speed import SPEED_FIGURES, measure_speed
from needle_gym.evaluation.tracking import (
    ACCEL_GRID,
    STD_GRID,
    RecordedRun,
    env_tracker_config,
    record_run,
    record_runs,
    replay,
    rms,
    study,
    tracking_study,
    tuned_tracker,
)

__all__ = [
    "ACCEL_GRID",
    "METRICS",
    "SPEED_FIGURES",
    "STD_GRID",
    "EpisodeLog",
    "InsertionRun",
    "RecordedRun",
    "benchmark_report",
    "env_tracker_config",
    "episode_seed",
    "make_agent",
    "measure_speed",
    "record_run",
    "record_runs",
    "replay",
    "rms",
    "run_episode",
    "run_episodes",
    "simulate",
    "study",
    "summarize",
    "summarize_by_medium",
    "target_depth_mm",
    "tracking_study",
    "trajectory_summary",
    "tuned_tracker",
]
