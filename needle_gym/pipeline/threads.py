"""The thread executors: the paper's bin-packed scheme and a stage pipeline.

:class:`BinPackedExecutor` is the paper's scheme: K worker threads, each takes a whole frame
through all bins, and a worker starts on the next frame once the previous frame has finished
its first bin (a baton held for bin 1). :class:`StagePipeline` is the alternative: one thread
per bin, frames handed on through bounded queues. Both only decide how worker threads walk the
bins; everything else (ordering, backpressure, errors, lifecycle) is the shared
:class:`~needle_gym.pipeline.base.Executor`.
"""

from __future__ import annotations

import queue
import threading
from typing import Any

from needle_gym.pipeline.base import END_OF_STREAM, POLL_S, Executor


class BinPackedExecutor(Executor):
    """The paper's executor: K threads, each runs whole frames; bin 1 is taken in turn.

    A worker holds a baton while it takes the next frame and runs its first bin, so frame n+1
    starts exactly when frame n has finished bin 1 (Fig. 6b); the other bins then overlap
    freely across threads. At best one frame per first-bin time, and never faster than the
    cores allow (T / cores per frame).
    """

    kind = "binpacked"

    def _make_threads(self) -> list[threading.Thread]:
        self._baton = threading.Lock()
        return [self.named_thread(self._worker, str(i)) for i in range(len(self.bins))]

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


class StagePipeline(Executor):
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
        return [self.named_thread(self._stage, f"bin{b}", b) for b in range(len(self.bins))]

    def _put(self, b: int, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._queues[b].put(item, timeout=POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _next_item(self, b: int) -> Any:
        if b == 0:
            if (taken := self._take()) is None:
                return END_OF_STREAM
            state = self._start_job(*taken)
            return None if state is None else (*taken, state)
        while not self._stop.is_set():
            try:
                return self._queues[b - 1].get(timeout=POLL_S)
            except queue.Empty:
                continue
        return END_OF_STREAM

    def _stage(self, b: int) -> None:
        last = b == len(self.bins) - 1
        while (item := self._next_item(b)) is not END_OF_STREAM:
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
            self._put(b, END_OF_STREAM)
