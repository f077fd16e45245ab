"""The machinery shared by every executor: intake, flow control, ordered output, errors.

:class:`Executor` holds what the thread executors (:mod:`needle_gym.pipeline.threads`) and the
process executor (:mod:`needle_gym.pipeline.processes`) have in common; a subclass only makes
its worker threads. All executors give results in frame order, bound the frames in flight
(backpressure on ``submit``), have a real-time mode dropping stale frames (``drop_stale=True``:
the newest frame replaces the one still waiting), record arrival-to-result latency, re-raise
worker errors as :class:`PipelineError` carrying ``frame_index``, and are context managers that
leave no thread alive.

Threads help because OpenCV (and most NumPy kernels) release the GIL. OpenCV's own thread pool
is set to ``cv2_threads`` (default 1) while an executor runs, and restored on close: with K
Python threads each starting parallel OpenCV regions, the two levels of parallelism would
oversubscribe the cores (and OpenCV runs concurrent parallel regions one at a time), so
frame-level threads with single-threaded filters are faster and steadier. The setting is
process-wide, so do not run two executors with different ``cv2_threads`` at once.
"""

from __future__ import annotations

import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2

from needle_gym.pipeline.packing import StepLocalizer

THREAD_PREFIX = "needle-pipeline"
POLL_S = 0.02  # how often blocked threads re-check the stop flag
END_OF_STREAM = object()  # end of input (process()) and of a stage queue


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


@dataclass
class Job:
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


class Executor:
    """Shared machinery: intake, flow control, ordered output, errors, lifecycle.

    Args:
        localizer: anything with ``start`` / ``steps`` / ``finish`` (:class:`StepLocalizer`).
        bins: step indices per bin, contiguous and in order (e.g. from :func:`pack_bins`);
            None is one bin (one thread: the sequential run).
        max_in_flight: frames held at once (waiting, running, or done but not consumed);
            ``submit`` blocks beyond it. Default: twice the number of bins, or the number of
            bins with ``drop_stale``.
        drop_stale: real-time mode: ``submit`` never blocks, a new frame replaces the one still
            waiting for a worker (latest-frame semantics), and ``n_dropped`` counts them.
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
        default_in_flight = len(self.bins) * (1 if drop_stale else 2)
        self.max_in_flight = default_in_flight if max_in_flight is None else int(max_in_flight)
        if self.max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {max_in_flight}")
        if cv2_threads is not None and cv2_threads < 0:
            raise ValueError(f"cv2_threads must be >= 0 or None, got {cv2_threads}")
        self.drop_stale, self.cv2_threads = bool(drop_stale), cv2_threads
        self.result_timeout_s, self.join_timeout_s = result_timeout_s, join_timeout_s
        self._cond = threading.Condition()  # guards everything below
        self._stop = threading.Event()
        self._pending: deque[Job] = deque()
        self._outputs: dict[int, FrameResult | PipelineError] = {}  # by sequence number
        self._n_submitted = self._n_taken = self._n_consumed = self._n_dropped = 0
        self._error: PipelineError | None = None  # the failure of the earliest frame
        self._abandoned: set[int] = set()  # running frames whose results are to be thrown away
        self._input_closed = self._started = self._closed = False
        self._saved_cv2_threads: int | None = None
        self.threads: list[threading.Thread] = []

    # -- lifecycle
    def start(self) -> Executor:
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

    def __enter__(self) -> Executor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- counters (the lock guards multi-field reads)
    @property
    def n_dropped(self) -> int:
        """Frames never processed: stale ones (``drop_stale``), waiting ones on early exit."""
        return self._n_dropped

    @property
    def n_submitted(self) -> int:
        return self._n_submitted

    @property
    def n_outstanding(self) -> int:
        """Frames submitted and neither consumed nor dropped."""
        with self._cond:
            return len(self._pending) + self._n_taken - self._n_consumed

    def _room(self, pending: bool) -> bool:
        """Whether one more frame may be held (running abandoned frames count too)."""
        held = self._n_taken - self._n_consumed + len(self._abandoned)
        return held + (len(self._pending) if pending else 0) < self.max_in_flight

    def _wait(self, deadline: float | None) -> bool:
        """Wait on the condition (lock held); False once the deadline has passed."""
        left = POLL_S * 10 if deadline is None else deadline - time.monotonic()
        if left <= 0:
            return False
        self._cond.wait(min(left, POLL_S * 10))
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
                self._n_dropped += len(self._pending)
                self._pending.clear()
            return self._push(frame, start_kwargs, arrival)

    def _push(self, frame: Any, kwargs: Mapping[str, Any] | None, arrival_s: float) -> int:
        job = Job(self._n_submitted, frame, dict(kwargs or {}), arrival_s)
        self._n_submitted += 1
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
                out = self._outputs.get(self._n_consumed)
                if isinstance(out, PipelineError):
                    raise out
                if out is not None:
                    del self._outputs[self._n_consumed]
                    self._n_consumed += 1
                    self._cond.notify_all()
                    return out
                if self._stop.is_set():
                    raise RuntimeError(f"{type(self).__name__} closed while waiting")
                if self._input_closed and not self._pending and self._n_consumed == self._n_taken:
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
            if self._pending or self._n_taken != self._n_consumed:
                raise RuntimeError("process()/map() need an idle executor (frames outstanding)")
        it, sent, got = iter(frames), 0, 0
        try:
            while True:
                while it is not None and sent - got < self.max_in_flight:
                    frame = next(it, END_OF_STREAM)
                    with self._cond:
                        if frame is END_OF_STREAM or self._error is not None:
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
            self._n_dropped += len(self._pending)
            self._pending.clear()
            for seq in range(self._n_consumed, self._n_taken):
                if self._outputs.pop(seq, None) is None:
                    self._abandoned.add(seq)
            self._n_consumed = self._n_taken
            self._cond.notify_all()

    # -- worker side
    def _take(self) -> tuple[int, Job] | None:
        """Next frame for a worker: (sequence number, job), or None when it should exit."""
        with self._cond:
            while not (self._stop.is_set() or self._error is not None):
                if self._pending and self._room(pending=False):
                    self._n_taken += 1
                    self._cond.notify_all()
                    return self._n_taken - 1, self._pending.popleft()
                if self._input_closed and not self._pending:
                    break
                self._cond.wait(POLL_S * 10)
            return None

    def _start_job(self, seq: int, job: Job) -> Any | None:
        try:
            return self.localizer.start(job.frame, **job.kwargs)
        except BaseException as exc:  # a worker must never die silently
            self._fail(seq, job, "start", exc)
            return None

    def _run_bin(self, b: int, seq: int, job: Job, state: Any) -> bool:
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

    def _finish_job(self, seq: int, job: Job, state: Any) -> None:
        try:
            out = FrameResult(job.index, self.localizer.finish(state), job.arrival_s,
                              time.perf_counter())
        except BaseException as exc:
            self._fail(seq, job, "finish", exc)
            return
        self._deliver(seq, out)

    def _fail(self, seq: int, job: Job, step: str, exc: BaseException) -> None:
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

    def named_thread(self, target: Callable[..., None], name: str, *args: Any) -> threading.Thread:
        name = f"{THREAD_PREFIX}-{self.kind}-{name}"
        return threading.Thread(target=target, args=args, name=name, daemon=True)
