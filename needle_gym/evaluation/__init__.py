"""Evaluation: what users call from Python to run, measure and summarize the environment.

- :mod:`.runner`: the benchmark's episodes in a scenario, one :class:`EpisodeRecord` each
  (:func:`evaluate`), on the backends of :mod:`.backends` (serial, processes, Ray).
- :mod:`.summary` and :mod:`.report`: figures with intervals, agent comparisons, the run folder
  (:func:`summarize_records`, :func:`compare_agents`, :func:`run_benchmark`, :func:`write_report`).
- :mod:`.episodes`: the agents by name (:func:`make_agent`), seeded episodes per medium
  (:func:`run_episodes`), :class:`EpisodeLog` and :func:`summarize`.
- :mod:`.speed`: the env's steps per second, single and vectorized (:func:`measure_speed`).
- :mod:`.tracking`: the paper's Kalman tracking study, Q/R tuning (:func:`tracking_study`).
- :mod:`.insertion`: one insertion and retraction without the image loop (:func:`simulate`).
- :mod:`.localizer`: the localizer on seeded rendered frames (:func:`evaluate_localizer`).
- :mod:`.target`: the target detector on seeded rendered frames (:func:`evaluate_target`).
- :mod:`.frames`: the localizer on your own files or video (:func:`localize_files`,
  :func:`localize_video`), scored against a ground-truth CSV (:func:`score`).
- :mod:`.timing`: Table I, step times and bin packing (:func:`measure_mode`).
- :mod:`.statistics`: Wilson and bootstrap intervals, IQM, probability of improvement,
  stratified bootstrap and the Mann-Whitney U test (:func:`wilson_interval`, ...).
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
    episode_seed,
    make_agent,
    run_episode,
    run_episodes,
    summarize,
    summarize_by_medium,
)
from needle_gym.evaluation.frames import (
    InputError,
    LocalizedFrame,
    localize_files,
    localize_video,
    read_ground_truth,
    score,
)
from needle_gym.evaluation.insertion import (
    InsertionRun,
    simulate,
    target_depth_mm,
    trajectory_summary,
)
from needle_gym.evaluation.localizer import evaluate as evaluate_localizer
from needle_gym.evaluation.localizer import evaluate_prior_path
from needle_gym.evaluation.report import BenchmarkResult, run_benchmark, write_report
from needle_gym.evaluation.runner import (
    EVAL_SEED_BASE,
    EpisodeRecord,
    evaluate,
    evaluation_seed,
    records_digest,
)
from needle_gym.evaluation.speed import SPEED_FIGURES, measure_speed
from needle_gym.evaluation.statistics import (
    bootstrap_ci,
    interquartile_mean,
    interquartile_mean_difference,
    mann_whitney_u,
    mean_probability_of_improvement,
    pooled_interquartile_mean,
    probability_of_improvement,
    stratified_bootstrap_ci,
    wilson_interval,
)
from needle_gym.evaluation.summary import compare_agents, summarize_records
from needle_gym.evaluation.target import evaluate_target
from needle_gym.evaluation.timing import measure_mode, timing_report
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
    "EVAL_SEED_BASE",
    "BenchmarkResult",
    "EpisodeRecord",
    "compare_agents",
    "evaluate",
    "evaluation_seed",
    "records_digest",
    "run_benchmark",
    "summarize_records",
    "write_report",
    "ACCEL_GRID",
    "METRICS",
    "SPEED_FIGURES",
    "STD_GRID",
    "EpisodeLog",
    "InputError",
    "InsertionRun",
    "LocalizedFrame",
    "RecordedRun",
    "bootstrap_ci",
    "env_tracker_config",
    "episode_seed",
    "evaluate_localizer",
    "evaluate_prior_path",
    "evaluate_target",
    "interquartile_mean",
    "interquartile_mean_difference",
    "localize_files",
    "localize_video",
    "make_agent",
    "mann_whitney_u",
    "mean_probability_of_improvement",
    "measure_mode",
    "measure_speed",
    "pooled_interquartile_mean",
    "probability_of_improvement",
    "read_ground_truth",
    "record_run",
    "record_runs",
    "replay",
    "rms",
    "run_episode",
    "run_episodes",
    "score",
    "simulate",
    "stratified_bootstrap_ci",
    "study",
    "summarize",
    "summarize_by_medium",
    "target_depth_mm",
    "timing_report",
    "tracking_study",
    "trajectory_summary",
    "tuned_tracker",
    "wilson_interval",
]
