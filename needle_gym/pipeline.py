"""Bin packing (paper section V, Table I): step timing, optimal bins, threaded executors.

A localizer is seen through a small protocol (:class:`StepLocalizer`): ``start(image, **kw)``
makes a per-frame state, ``steps()`` lists the ordered ``(name, fn)`` steps that each mutate only
the state they are given, and ``finish(state)`` makes the result. A *job* is
``state = start(frame); run every bin's steps on state; result = finish(state)``.

- :func:`time_steps` times each step over N frames (Table I); :func:`pack_bins` splits the
  ordered steps into K contiguous bins minimizing the slowest bin, exactly (dynamic programming).
- :class:`BinPackedExecutor` is the paper's scheme: K worker threads, each takes a whole frame
  through all bins, and a worker starts on the next frame once the previous frame has finished
  its first bin (a baton held for bin 1). :class:`StagePipeline` is the alternative: one thread
  per bin, frames handed on through bounded queues.
- Both: results in frame order, bounded in-flight frames (backpressure on ``submit``), a
  real-time mode dropping stale frames (``drop_stale=True``: the newest frame replaces the one
  still waiting), arrival-to-result latency, worker errors re-raised as :class:`PipelineError`
  carrying ``frame_index``, context managers that leave no thread alive.

Threads help because OpenCV (and most NumPy kernels) release the GIL. OpenCV's own thread pool
is set to ``cv2_threads`` (default 1) while an executor runs, and restored on close: with K
Python threads each starting parallel OpenCV regions, the two levels of parallelism would
oversubscribe the cores (and OpenCV runs concurrent parallel regions one at a time), so
frame-level threads with single-threaded filters are faster and steadier. The setting is
process-wide, so do not run two executors with different ``cv2_threads`` at once.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np

THREAD_EXECUTORS = ("binpacked", "stage")
EXECUTORS = (*THREAD_EXECUTORS, "processes")
# Measured with scripts/timing.py on the 2-core dev machine: the faster of the two (see README).
DEFAULT_EXECUTOR = "binpacked"
THREAD_PREFIX = "needle-pipeline"
_POLL_S = 0.02  # how often blocked threads re-check the stop flag

Step = tuple[str, Callable[[Any], None]]


class StepLocalizer(Protocol):
    """What the executors need from a localizer (``needle_gym.localizer.Localizer`` fits)."""

    def start(self, image: Any, **kwargs: Any) -> Any: ...

    def steps(self) -> Sequence[Step]: ...

    def finish(self, state: Any) -> Any: ...


@dataclass(frozen=True)
class StepTiming:
    """One row of Table I: a step's mean and standard deviation over the timed frames."""

    name: str
    mean_ms: float
    std_ms: float
    samples_n: int


@dataclass(frozen=True)
class FrameResult:
    """A result with its frame index (submission order) and arrival/done times (perf_counter)."""

    index: int
    result: Any
    arrival_s: float
    done_s: float

    @property
    def latency_s(self) -> float:
        return self.done_s - self.arrival_s


class PipelineError(RuntimeError):
    """A step raised while processing a frame; the original exception is ``__cause__``."""

    def __init__(self, frame_index: int, step: str, cause: BaseException) -> None:
        super().__init__(f"frame {frame_index} failed in step {step!r}: {cause!r}")
        self.frame_index = frame_index
        self.step = step


# ----------------------------------------------------------------------------- timing, packing


def time_steps(
    localizer: StepLocalizer,
    frames: Sequence[Any],
    *,
    warmup_n: int = 1,
    start_kwargs: Mapping[str, Any] | None = None,
) -> list[StepTiming]:
    """Time each step of ``localizer`` over ``frames`` (after ``warmup_n`` untimed frames).

    Returns:
        One :class:`StepTiming` per step, in step order (std is the population std).
    """
    if len(frames) == 0:
        raise ValueError("time_steps needs at least one frame")
    if warmup_n < 0:
        raise ValueError(f"warmup_n must be >= 0, got {warmup_n}")
    steps = list(localizer.steps())
    kwargs = dict(start_kwargs or {})
    for frame in frames[: min(warmup_n, len(frames))]:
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


# ----------------------------------------------------------------------------- executors


@dataclass
class _Job:
    index: int
    frame: Any
    kwargs: Mapping[str, Any]
    arrival_s: float


def _validate_bins(bins: Sequence[Sequence[int]], n_steps: int) -> list[list[int]]:
    out = [[int(i) for i in b] for b in bins]
    if not out or any(not b for b in out):
        raise ValueError(f"bins must be a non-empty list of non-empty bins, got {bins!r}")
    if [i for b in out for i in b] != list(range(n_steps)):
        raise ValueError(f"bins must cover steps 0..{n_steps - 1} in order, got {bins!r}")
    return out


class _Executor:
    """Shared machinery: intake, flow control, ordered output, errors, lifecycle.

    Args:
        localizer: anything with ``start`` / ``steps`` / ``finish`` (:class:`StepLocalizer`).
        bins: step indices per bin, contiguous and in order (e.g. from :func:`pack_bins`);
            None is one bin (one thread: the sequential run).
        max_in_flight: frames held at once (waiting, running, or done but not consumed);
            ``submit`` blocks beyond it. Default: twice the number of bins, or the number of
            bins with ``drop_stale``.
        drop_stale: real-time mode: ``submit`` never blocks, a new frame replaces the one still
            waiting for a worker (latest-frame semantics), and ``dropped_n`` counts them.
        cv2_threads: OpenCV's thread count while running (restored on close); None: untouched.
        result_timeout_s: default timeout of :meth:`get` (None: wait for ever).
        join_timeout_s: how long :meth:`close` waits for each thread.
    """

    kind = "base"

    def __init__(self, localizer: StepLocalizer, bins: Sequence[Sequence[int]] | None = None, *,
                 max_in_flight: int | None = None, drop_stale: bool = False,
                 cv2_threads: int | None = 1, result_timeout_s: float | None = None,
                 join_timeout_s: float = 10.0) -> None:
        steps = list(localizer.steps())
        if not steps:
            raise ValueError("the localizer has no steps")
        self.localizer = localizer
        self.bins = _validate_bins([list(range(len(steps)))] if bins is None else bins, len(steps))
        self._bin_steps = [[steps[i] for i in b] for b in self.bins]
        # Real time keeps no more frames than threads (more would only wait and add latency).
        default_n = len(self.bins) * (1 if drop_stale else 2)
        self.max_in_flight = default_n if max_in_flight is None else int(max_in_flight)
        if self.max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        if cv2_threads is not None and cv2_threads < 0:
            raise ValueError(f"cv2_threads must be >= 0 or None, got {cv2_threads}")
        self.drop_stale, self.cv2_threads = bool(drop_stale), cv2_threads
        self.result_timeout_s, self.join_timeout_s = result_timeout_s, join_timeout_s
        self._cond = threading.Condition()  # guards everything below
        self._stop = threading.Event()
        self._pending: deque[_Job] = deque()
        self._outputs: dict[int, FrameResult | PipelineError] = {}  # by sequence number
        self._submitted_n = self._taken_n = self._consumed_n = self._dropped_n = 0
        self._error: PipelineError | None = None  # the failure of the earliest frame
        self._abandoned: set[int] = set()  # running frames whose results are to be thrown away
        self._input_closed = self._started = self._closed = False
        self._saved_cv2_threads: int | None = None
        self.threads: list[threading.Thread] = []

    # -- lifecycle
    def start(self) -> _Executor:
        """Start the worker threads (done on first use; idempotent)."""
        with self._cond:
            if self._closed:
                raise RuntimeError(f"{type(self).__name__} is closed")
            if self._started:
                return self
            self._started = True
        if self.cv2_threads is not None:
            self._saved_cv2_threads = cv2.getNumThreads()
            cv2.setNumThreads(self.cv2_threads)
        self.threads = self._make_threads()
        for t in self.threads:
            t.start()
        return self

    def close(self) -> None:
        """Stop every thread (abandoning unfinished frames) and restore OpenCV's thread count."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            self._cond.notify_all()
        for t in self.threads:
            t.join(self.join_timeout_s)
        if self._saved_cv2_threads is not None:
            cv2.setNumThreads(self._saved_cv2_threads)
        if alive := [t.name for t in self.threads if t.is_alive()]:
            warnings.warn(f"pipeline threads still running after close: {alive}", stacklevel=2)

    def __enter__(self) -> _Executor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- counters (the lock guards multi-field reads)
    @property
    def dropped_n(self) -> int:
        """Frames never processed: stale ones (``drop_stale``), waiting ones on early exit."""
        return self._dropped_n

    @property
    def submitted_n(self) -> int:
        return self._submitted_n

    @property
    def outstanding_n(self) -> int:
        """Frames submitted and neither consumed nor dropped."""
        with self._cond:
            return len(self._pending) + self._taken_n - self._consumed_n

    def _room(self, pending: bool) -> bool:
        """Whether one more frame may be held (running abandoned frames count too)."""
        held = self._taken_n - self._consumed_n + len(self._abandoned)
        return held + (len(self._pending) if pending else 0) < self.max_in_flight

    def _wait(self, deadline: float | None) -> bool:
        """Wait on the condition (lock held); False once the deadline has passed."""
        left = _POLL_S * 10 if deadline is None else deadline - time.monotonic()
        if left <= 0:
            return False
        self._cond.wait(min(left, _POLL_S * 10))
        return True

    def _check_usable(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")
        if self._input_closed:
            raise RuntimeError("input was ended with end_input()")

    # -- producer side
    def submit(self, frame: Any, *, start_kwargs: Mapping[str, Any] | None = None,
               arrival_s: float | None = None, timeout_s: float | None = None) -> int:
        """Hand a frame in; returns its index. Blocks while ``max_in_flight`` are held.

        ``arrival_s`` (``time.perf_counter()`` clock) defaults to now. With ``drop_stale`` it
        never blocks: the newest frame replaces the one still waiting.

        Raises:
            TimeoutError: no room within ``timeout_s`` (backpressure).
            PipelineError: an earlier frame failed.
        """
        self.start()
        arrival = time.perf_counter() if arrival_s is None else arrival_s
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            self._check_usable()
            while not (self.drop_stale or self._room(pending=True)):
                if not self._wait(deadline):
                    raise TimeoutError(f"no room for a frame within {timeout_s} s (backpressure)")
                self._check_usable()
            if self.drop_stale:
                self._dropped_n += len(self._pending)
                self._pending.clear()
            return self._push(frame, start_kwargs, arrival)

    def _push(self, frame: Any, kwargs: Mapping[str, Any] | None, arrival_s: float) -> int:
        job = _Job(self._submitted_n, frame, dict(kwargs or {}), arrival_s)
        self._submitted_n += 1
        self._pending.append(job)
        self._cond.notify_all()
        return job.index

    def end_input(self) -> None:
        """No more frames: :meth:`results` ends after the last one."""
        with self._cond:
            self._input_closed = True
            self._cond.notify_all()

    # -- consumer side
    def get(self, timeout_s: float | None = None) -> FrameResult | None:
        """The next result in frame order, or None once the input has ended and all are out.

        Raises:
            PipelineError: the next frame failed (raised again on later calls).
            TimeoutError: nothing within ``timeout_s`` (default ``result_timeout_s``).
        """
        timeout_s = self.result_timeout_s if timeout_s is None else timeout_s
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while True:
                out = self._outputs.get(self._consumed_n)
                if isinstance(out, PipelineError):
                    raise out
                if out is not None:
                    del self._outputs[self._consumed_n]
                    self._consumed_n += 1
                    self._cond.notify_all()
                    return out
                if self._stop.is_set():
                    raise RuntimeError(f"{type(self).__name__} closed while waiting")
                if self._input_closed and not self._pending and self._consumed_n == self._taken_n:
                    return None
                if not self._wait(deadline):
                    raise TimeoutError(f"no result within {timeout_s} s")

    def results(self, timeout_s: float | None = None) -> Iterator[FrameResult]:
        """Results in frame order until :meth:`end_input` and the last result."""
        while (r := self.get(timeout_s)) is not None:
            yield r

    def process(self, frames: Iterable[Any], *,
                start_kwargs: Mapping[str, Any] | None = None) -> Iterator[FrameResult]:
        """Run ``frames`` through, lossless (even with ``drop_stale``), results in frame order.

        Frames are pulled lazily, at most ``max_in_flight`` ahead of the consumer. If this call
        started the executor it also closes it at the end (even on break or error); otherwise
        breaking out drops the waiting frames and discards the results of the started ones.
        """
        owned = not self._started
        self.start()
        with self._cond:
            self._check_usable()
            if self._pending or self._taken_n != self._consumed_n:
                raise RuntimeError("process()/map() need an idle executor (frames outstanding)")
        it, sent, got = iter(frames), 0, 0
        try:
            while True:
                while it is not None and sent - got < self.max_in_flight:
                    frame = next(it, _END)
                    with self._cond:
                        if frame is _END or self._error is not None:
                            it = None  # exhausted, or failed: deliver up to the failure
                            break
                        self._check_usable()
                        self._push(frame, start_kwargs, time.perf_counter())
                    sent += 1
                if got == sent:
                    return
                out = self.get()
                assert out is not None  # the input is never ended here
                got += 1
                yield out
        except BaseException:  # break (GeneratorExit), a failing source, a failed frame
            if not owned:
                self._discard_outstanding()
            raise
        finally:
            if owned:
                self.close()

    def map(self, frames: Iterable[Any], *,
            start_kwargs: Mapping[str, Any] | None = None) -> Iterator[Any]:
        """Like :meth:`process` but yields the bare results (equal to :func:`run_sequential`)."""
        for out in self.process(frames, start_kwargs=start_kwargs):
            yield out.result

    def _discard_outstanding(self) -> None:
        """Early exit of process(): drop waiting frames, throw away the started ones' results."""
        with self._cond:
            self._dropped_n += len(self._pending)
            self._pending.clear()
            for seq in range(self._consumed_n, self._taken_n):
                if self._outputs.pop(seq, None) is None:
                    self._abandoned.add(seq)
            self._consumed_n = self._taken_n
            self._cond.notify_all()

    # -- worker side
    def _take(self) -> tuple[int, _Job] | None:
        """Next frame for a worker: (sequence number, job), or None when it should exit."""
        with self._cond:
            while not (self._stop.is_set() or self._error is not None):
                if self._pending and self._room(pending=False):
                    self._taken_n += 1
                    self._cond.notify_all()
                    return self._taken_n - 1, self._pending.popleft()
                if self._input_closed and not self._pending:
                    break
                self._cond.wait(_POLL_S * 10)
            return None

    def _start_job(self, seq: int, job: _Job) -> Any | None:
        try:
            return self.localizer.start(job.frame, **job.kwargs)
        except BaseException as exc:  # a worker must never die silently
            self._fail(seq, job, "start", exc)
            return None

    def _run_bin(self, b: int, seq: int, job: _Job, state: Any) -> bool:
        """Run bin ``b`` on ``state``; False on error or stop (the frame is then abandoned)."""
        for name, fn in self._bin_steps[b]:
            if self._stop.is_set():
                return False
            try:
                fn(state)
            except BaseException as exc:
                self._fail(seq, job, name, exc)
                return False
        return True

    def _finish_job(self, seq: int, job: _Job, state: Any) -> None:
        try:
            out = FrameResult(job.index, self.localizer.finish(state), job.arrival_s,
                              time.perf_counter())
        except BaseException as exc:
            self._fail(seq, job, "finish", exc)
            return
        self._deliver(seq, out)

    def _fail(self, seq: int, job: _Job, step: str, exc: BaseException) -> None:
        err = PipelineError(job.index, step, exc)
        err.__cause__ = exc
        self._deliver(seq, err)

    def _deliver(self, seq: int, out: FrameResult | PipelineError) -> None:
        with self._cond:
            self._cond.notify_all()
            if seq in self._abandoned:
                self._abandoned.discard(seq)
                return
            self._outputs[seq] = out
            if isinstance(out, PipelineError) and (
                self._error is None or out.frame_index < self._error.frame_index
            ):
                self._error = out

    def _make_threads(self) -> list[threading.Thread]:
        raise NotImplementedError

    def _thread(self, target: Callable[..., None], name: str, *args: Any) -> threading.Thread:
        name = f"{THREAD_PREFIX}-{self.kind}-{name}"
        return threading.Thread(target=target, args=args, name=name, daemon=True)


class BinPackedExecutor(_Executor):
    """The paper's executor: K threads, each runs whole frames; bin 1 is taken in turn.

    A worker holds a baton while it takes the next frame and runs its first bin, so frame n+1
    starts exactly when frame n has finished bin 1 (Fig. 6b); the other bins then overlap
    freely across threads. At best one frame per first-bin time, and never faster than the
    cores allow (T / cores per frame).
    """

    kind = "binpacked"

    def _make_threads(self) -> list[threading.Thread]:
        self._baton = threading.Lock()
        return [self._thread(self._worker, str(i)) for i in range(len(self.bins))]

    def _worker(self) -> None:
        while True:
            with self._baton:
                if (taken := self._take()) is None:
                    return
                seq, job = taken
                state = self._start_job(seq, job)
                ok = state is not None and self._run_bin(0, seq, job, state)
            if ok and all(self._run_bin(b, seq, job, state) for b in range(1, len(self.bins))):
                self._finish_job(seq, job, state)


_END = object()


class StagePipeline(_Executor):
    """One thread per bin; frames pass from bin to bin through bounded queues (``queue_size``).

    At best one frame per slowest-bin time; like the paper's executor, capped by the cores.
    """

    kind = "stage"

    def __init__(self, *args: Any, queue_size: int = 1, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        self.queue_size = queue_size

    def _make_threads(self) -> list[threading.Thread]:
        self._queues = [queue.Queue(self.queue_size) for _ in self.bins[1:]]
        return [self._thread(self._stage, f"bin{b}", b) for b in range(len(self.bins))]

    def _put(self, b: int, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._queues[b].put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _next_item(self, b: int) -> Any:
        if b == 0:
            if (taken := self._take()) is None:
                return _END
            state = self._start_job(*taken)
            return None if state is None else (*taken, state)
        while not self._stop.is_set():
            try:
                return self._queues[b - 1].get(timeout=_POLL_S)
            except queue.Empty:
                continue
        return _END

    def _stage(self, b: int) -> None:
        last = b == len(self.bins) - 1
        while (item := self._next_item(b)) is not _END:
            if item is None:  # start() failed; already recorded
                continue
            seq, job, state = item
            if not self._run_bin(b, seq, job, state):
                continue
            if last:
                self._finish_job(seq, job, state)
            elif not self._put(b, item):
                return
        if not last:
            self._put(b, _END)


def make_executor(
    localizer: StepLocalizer,
    bins: Sequence[Sequence[int]] | None = None,
    *,
    kind: str = DEFAULT_EXECUTOR,
    **kwargs: Any,
) -> _Executor:
    """Build the executor named ``kind`` (one of :data:`EXECUTORS`)."""
    from needle_gym.pipeline_processes import ProcessExecutor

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


def measure_throughput(executor: _Executor, frames: Sequence[Any]) -> Throughput:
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


def replay(executor: _Executor, frames: Iterable[Any], fps: float) -> list[FrameResult]:
    """Feed ``frames`` to ``executor`` as a live source at ``fps`` and collect the results.

    A producer thread submits frame i at ``t0 + i / fps`` (its arrival time) and then ends the
    input; the calling thread consumes. Use ``drop_stale=True`` for latest-frame semantics (the
    executor's ``dropped_n`` then counts the frames it skipped), otherwise a source faster than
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
                    time.sleep(min(wait_s, _POLL_S))
                while not halt.is_set():
                    try:
                        executor.submit(frame, arrival_s=t0 + i / fps, timeout_s=_POLL_S)
                        break
                    except TimeoutError:
                        continue
                if halt.is_set():
                    return
        except BaseException as exc:  # reported to the consumer below
            failure.append(exc)
        finally:
            executor.end_input()

    producer = executor._thread(produce, "source")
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



def __getattr__(name: str) -> Any:
    # the process executor lives in its own module, which builds on this one: load it lazily
    # (an eager import here would be circular when a spawned worker imports that module first)
    if name == "ProcessExecutor":
        from needle_gym.pipeline_processes import ProcessExecutor

        return ProcessExecutor
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
