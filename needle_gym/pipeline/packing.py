"""Step timing and optimal bin packing (paper section V, Table I): the model of a localizer.

A localizer is seen through a small protocol (:class:`StepLocalizer`): ``start(image, **kw)``
makes a per-frame state, ``steps()`` lists the ordered ``(name, fn)`` steps that each mutate only
the state they are given, and ``finish(state)`` makes the result. A *job* is
``state = start(frame); run every bin's steps on state; result = finish(state)``.

:func:`time_steps` times each step over N frames (Table I); :func:`pack_bins` splits the ordered
steps into K contiguous bins minimizing the slowest bin, exactly (dynamic programming);
:func:`run_sequential` is the single-threaded reference. This is plain computation with no
threads, kept apart from the executors (:mod:`needle_gym.pipeline.base`) that run the bins.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

Step = tuple[str, Callable[[Any], None]]


class StepLocalizer(Protocol):
    """What the executors need from a localizer (:class:`needle_gym.localization.Localizer`)."""

    def start(self, image: Any, **kwargs: Any) -> Any: ...

    def steps(self) -> Sequence[Step]: ...

    def finish(self, state: Any) -> Any: ...


@dataclass(frozen=True)
class StepTiming:
    """One row of Table I: a step's mean and standard deviation over the timed frames."""

    name: str
    mean_ms: float
    std_ms: float
    n_samples: int


def time_steps(
    localizer: StepLocalizer,
    frames: Sequence[Any],
    *,
    n_warmup: int = 1,
    start_kwargs: Mapping[str, Any] | None = None,
) -> list[StepTiming]:
    """Time each step of ``localizer`` over ``frames`` (after ``n_warmup`` untimed frames).

    Returns:
        One :class:`StepTiming` per step, in step order (std is the population std).
    """
    if len(frames) == 0:
        raise ValueError("time_steps needs at least one frame")
    if n_warmup < 0:
        raise ValueError(f"n_warmup must be >= 0, got {n_warmup}")
    steps = list(localizer.steps())
    kwargs = dict(start_kwargs or {})
    for frame in frames[: min(n_warmup, len(frames))]:
        _run_job(localizer, steps, frame, kwargs)
    samples = np.zeros((len(frames), len(steps)))
    for i, frame in enumerate(frames):
        state = localizer.start(frame, **kwargs)
        for j, (_, fn) in enumerate(steps):
            t0 = time.perf_counter()
            fn(state)
            samples[i, j] = time.perf_counter() - t0
        localizer.finish(state)
    ms = samples * 1e3
    return [
        StepTiming(name, float(ms[:, j].mean()), float(ms[:, j].std()), len(frames))
        for j, (name, _) in enumerate(steps)
    ]


def _check_times(times: Sequence[float]) -> list[float]:
    vals = [float(t) for t in times]
    if not vals:
        raise ValueError("need at least one step time")
    if any(not math.isfinite(t) or t < 0 for t in vals):
        raise ValueError(f"step times must be finite and >= 0, got {vals}")
    return vals


def pack_bins(times: Sequence[float], k: int) -> list[list[int]]:
    """Split ordered steps into ``min(k, len(times))`` contiguous, non-empty bins, optimally.

    Minimizes the largest bin total exactly: ``best[j][i]`` is the smallest possible slowest
    bin when the first ``i`` steps go into ``j`` bins (O(k n^2)).

    Returns:
        The step indices of each bin, in order.
    """
    vals = _check_times(times)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ValueError(f"k must be an int >= 1, got {k!r}")
    n, m = len(vals), min(k, len(vals))
    prefix = np.concatenate([[0.0], np.cumsum(vals)]).tolist()
    best = [[math.inf] * (n + 1) for _ in range(m + 1)]
    cut = [[0] * (n + 1) for _ in range(m + 1)]
    best[0][0] = 0.0
    for j in range(1, m + 1):
        for i in range(j, n - (m - j) + 1):
            for s in range(j - 1, i):
                cost = max(best[j - 1][s], prefix[i] - prefix[s])
                if cost < best[j][i]:
                    best[j][i], cut[j][i] = cost, s
    bins: list[list[int]] = []
    i = n
    for j in range(m, 0, -1):
        s = cut[j][i]
        bins.append(list(range(s, i)))
        i = s
    return bins[::-1]


def bin_of_step(bins: Sequence[Sequence[int]]) -> list[int]:
    """The bin index of each step (the "Bin" column of Table I, 0-based)."""
    return [b for b, idx in enumerate(bins) for _ in idx]


def bin_times(times: Sequence[float], bins: Sequence[Sequence[int]]) -> list[float]:
    """The total time of each bin."""
    return [float(sum(times[i] for i in b)) for b in bins]


def _run_job(localizer: StepLocalizer, steps: Sequence[Step], frame: Any, kw: Mapping) -> Any:
    state = localizer.start(frame, **kw)
    for _, fn in steps:
        fn(state)
    return localizer.finish(state)


def run_sequential(
    localizer: StepLocalizer,
    frames: Iterable[Any],
    *,
    start_kwargs: Mapping[str, Any] | None = None,
) -> list[Any]:
    """The reference: each frame's job run in turn on the calling thread."""
    steps = list(localizer.steps())
    return [_run_job(localizer, steps, f, dict(start_kwargs or {})) for f in frames]
