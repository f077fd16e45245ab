"""The executors by name, and their measurement.

:func:`make_executor` builds one by name (:data:`EXECUTORS`); :func:`measure_throughput`,
:func:`replay` (a live source at a frame rate) and :func:`results_equal` measure and check them.
Import from :mod:`needle_gym.pipeline`, which re-exports the public names of its modules.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.pipeline.base import POLL_S, THREAD_PREFIX, Executor, FrameResult, PipelineError
from needle_gym.pipeline.packing import (
    Step,
    StepLocalizer,
    StepTiming,
    bin_of_step,
    bin_times,
    pack_bins,
    run_sequential,
    time_steps,
)
from needle_gym.pipeline.processes import ProcessExecutor
from needle_gym.pipeline.threads import BinPackedExecutor, StagePipeline

__all__ = ["DEFAULT_EXECUTOR", "EXECUTORS", "THREAD_EXECUTORS", "THREAD_PREFIX",
           "BinPackedExecutor", "FrameResult", "PipelineError", "ProcessExecutor",
           "StagePipeline", "Step", "StepLocalizer", "StepTiming", "Throughput", "bin_of_step",
           "bin_times", "make_executor", "measure_throughput", "pack_bins", "replay",
           "results_equal", "run_sequential", "time_steps"]

THREAD_EXECUTORS = ("binpacked", "stage")
EXECUTORS = (*THREAD_EXECUTORS, "processes")
# The default executor; `needle-gym timing` measures which one is fastest on a machine.
DEFAULT_EXECUTOR = "binpacked"


def make_executor(
    localizer: StepLocalizer,
    bins: Sequence[Sequence[int]] | None = None,
    *,
    kind: str = DEFAULT_EXECUTOR,
    **kwargs: Any,
) -> Executor:
    """Build the executor named ``kind`` (one of :data:`EXECUTORS`)."""
    classes = {"binpacked": BinPackedExecutor, "stage": StagePipeline,
               "processes": ProcessExecutor}
    if kind not in classes:
        raise ValueError(f"kind must be one of {EXECUTORS}, got {kind!r}")
    return classes[kind](localizer, bins, **kwargs)


@dataclass(frozen=True)
class Throughput:
    """Wall time per frame through an executor, the arrival-to-result latency, the results.

    ``interval_std_ms`` is the spread of the times between consecutive results (the paper's
    "13.28 +/- 3.30 ms" per frame).
    """

    ms_per_frame: float
    fps: float
    latency_mean_ms: float
    latency_std_ms: float
    interval_std_ms: float
    results: list[Any]


def measure_throughput(executor: Executor, frames: Sequence[Any]) -> Throughput:
    """Run ``frames`` through a not yet started ``executor`` (it is closed afterwards)."""
    if len(frames) == 0:
        raise ValueError("measure_throughput needs at least one frame")
    with executor:
        t0 = time.perf_counter()
        outs = list(executor.process(frames))
        wall_s = time.perf_counter() - t0
    lat_ms = np.array([o.latency_s for o in outs]) * 1e3
    gaps_ms = np.diff([o.done_s for o in outs]) * 1e3 if len(outs) > 1 else np.zeros(1)
    ms = wall_s * 1e3 / len(frames)
    return Throughput(ms, 1e3 / ms, float(lat_ms.mean()), float(lat_ms.std()),
                      float(gaps_ms.std()), [o.result for o in outs])


def replay(executor: Executor, frames: Iterable[Any], fps: float) -> list[FrameResult]:
    """Feed ``frames`` to ``executor`` as a live source at ``fps`` and collect the results.

    A producer thread submits frame i at ``t0 + i / fps`` (its arrival time) and then ends the
    input; the calling thread consumes. Use ``drop_stale=True`` for latest-frame semantics (the
    executor's ``n_dropped`` then counts the frames it skipped), otherwise a source faster than
    the pipeline is held back and its frames arrive late (latency then grows).
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps!r}")
    executor.start()
    halt = threading.Event()
    failure: list[BaseException] = []

    def produce() -> None:
        t0 = time.perf_counter()
        try:
            for i, frame in enumerate(frames):
                while (wait_s := t0 + i / fps - time.perf_counter()) > 0 and not halt.is_set():
                    time.sleep(min(wait_s, POLL_S))
                while not halt.is_set():
                    try:
                        executor.submit(frame, arrival_s=t0 + i / fps, timeout_s=POLL_S)
                        break
                    except TimeoutError:
                        continue
                if halt.is_set():
                    return
        except BaseException as exc:  # reported to the consumer below
            failure.append(exc)
        finally:
            executor.end_input()

    producer = executor.named_thread(produce, "source")
    producer.start()
    try:
        outs = list(executor.results())
    finally:
        halt.set()
        producer.join(executor.join_timeout_s)
    if failure:
        raise failure[0]
    return outs


def results_equal(a: Any, b: Any, *, ignore: Sequence[str] = ()) -> bool:
    """Exact deep equality of results: dataclass fields (minus ``ignore``), arrays, containers.

    For results such as ``LocalizationResult`` whose array fields make ``==`` ambiguous, and
    whose ``step_ms`` timings legitimately differ between runs.
    """
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return False
        return all(results_equal(getattr(a, f.name), getattr(b, f.name), ignore=ignore)
                   for f in dataclasses.fields(a) if f.name not in ignore)
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(results_equal(a[k], b[k], ignore=ignore) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return (type(a) is type(b) and len(a) == len(b)
                and all(results_equal(x, y, ignore=ignore) for x, y in zip(a, b, strict=True)))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)
