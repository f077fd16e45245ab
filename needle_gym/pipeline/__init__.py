"""Bin packing (paper section V, Table I): the localizer's steps packed into bins and run.

- :mod:`.packing`: the step protocol (:class:`StepLocalizer`), step timing (:func:`time_steps`),
  the exact bin packing (:func:`pack_bins`), the sequential reference.
- :mod:`.base`: what every executor shares (intake, backpressure, ``drop_stale``, ordered
  results, :class:`PipelineError`, lifecycle, OpenCV's thread count).
- :mod:`.threads`: :class:`BinPackedExecutor` (the paper's scheme) and :class:`StagePipeline`.
- :mod:`.processes`: :class:`ProcessExecutor` (whole frames in worker processes).
- :mod:`.executors`: :func:`make_executor`, :func:`measure_throughput`, :func:`replay`.
"""

from __future__ import annotations

from needle_gym.pipeline.base import Executor
from needle_gym.pipeline.executors import (
    DEFAULT_EXECUTOR,
    EXECUTORS,
    THREAD_EXECUTORS,
    THREAD_PREFIX,
    BinPackedExecutor,
    FrameResult,
    PipelineError,
    ProcessExecutor,
    StagePipeline,
    Step,
    StepLocalizer,
    StepTiming,
    Throughput,
    bin_of_step,
    bin_times,
    make_executor,
    measure_throughput,
    pack_bins,
    replay,
    results_equal,
    run_sequential,
    time_steps,
)

__all__ = [
    "DEFAULT_EXECUTOR", "EXECUTORS", "THREAD_EXECUTORS", "THREAD_PREFIX",
    "BinPackedExecutor", "FrameResult", "PipelineError", "ProcessExecutor",
    "StagePipeline", "Step", "StepLocalizer", "StepTiming", "Throughput", "bin_of_step",
    "bin_times", "make_executor", "measure_throughput", "pack_bins", "replay",
    "results_equal", "run_sequential", "time_steps",
    "Executor",
]
