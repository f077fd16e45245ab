"""The process executor: whole frames in worker processes, for localizers bound by the GIL.

Threads overlap only while a step runs outside Python's lock. OpenCV's large filters release it
(the faithful localizer), but the fast localizer's many small NumPy calls hold it, so only
separate processes run its frames side by side. Each worker gets the pickled localizer once and
runs whole frames; results come back in frame order through the same machinery as the thread
executors (:mod:`needle_gym.pipeline.base`). Scripts that use it need an ``if __name__ ==
"__main__":`` guard (processes are spawned).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import threading
import time
from collections.abc import Sequence
from typing import Any

import cv2

from needle_gym.pipeline.base import POLL_S, THREAD_PREFIX, Executor, FrameResult, Job
from needle_gym.pipeline.packing import StepLocalizer


def _portable_exception(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError carrying its type and message."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _process_worker(conn: Any, localizer_blob: bytes, cv2_threads: int) -> None:
    """A worker process: build the localizer once, then run whole frames until told to stop.

    Protocol on ``conn``: it sends ``("ready", None)`` (or ``("init", exc)``), then for each
    ``(seq, frame, kwargs)`` received answers ``(seq, "ok", result)`` or
    ``(seq, step_name, exc)``; ``None`` received means exit.
    """
    # Ctrl-C is the parent's to handle: it closes the executor, which stops the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(cv2_threads)  # the cores are shared out between processes, not filters
    try:
        localizer = pickle.loads(localizer_blob)
        steps = list(localizer.steps())
    except BaseException as exc:
        conn.send(("init", _portable_exception(exc)))
        return
    conn.send(("ready", None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):  # the parent went away or was stopped
            return
        if msg is None:
            return
        seq, frame, kwargs = msg
        step = "start"
        try:
            state = localizer.start(frame, **kwargs)
            for name, fn in steps:
                step = name
                fn(state)
            step = "finish"
            conn.send((seq, "ok", localizer.finish(state)))
        except Exception as exc:
            conn.send((seq, step, _portable_exception(exc)))


def _drain(conn: Any) -> None:
    try:
        while conn.poll(0):
            conn.recv()
    except (EOFError, OSError):
        pass


class ProcessExecutor(Executor):
    """``n_workers`` processes, each running whole frames through all the steps.

    Threads cannot speed up the fast localizer: its steps are many small NumPy calls that hold
    the GIL between them. Processes each have their own interpreter (and GIL), so frames really
    run side by side. The localizer is pickled once per worker (it is configuration) and built
    there; frames (uint8) and results travel through one pipe per worker. One dispatcher thread
    per worker takes the next frame from the shared intake, sends it, and delivers the answer,
    so ordering, backpressure, ``drop_stale`` and errors behave as in the thread executors.
    ``bins`` is accepted for a uniform signature but unused (no frame is split across processes).

    Args:
        n_workers: worker processes (default ``os.cpu_count()``).
        mp_context: multiprocessing start method, ``"spawn"`` or ``"forkserver"`` (no fork:
            forking a process with running threads and OpenCV's pool is unsafe).
        start_timeout_s: how long :meth:`start` waits for the workers to be ready.
        n_prefetch: frames sent ahead to each worker (default 2; 1 with ``drop_stale``).
        Others as in the thread executors; ``cv2_threads`` (default 1) also applies in workers.
    """

    kind = "processes"

    def __init__(self, localizer: StepLocalizer, bins: Sequence[Sequence[int]] | None = None, *,
                 n_workers: int | None = None, mp_context: str = "spawn",
                 start_timeout_s: float = 60.0, n_prefetch: int | None = None,
                 max_in_flight: int | None = None, **kwargs: Any) -> None:
        n = (os.cpu_count() or 1) if n_workers is None else n_workers
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"n_workers must be an int >= 1, got {n_workers!r}")
        if mp_context not in ("spawn", "forkserver"):
            raise ValueError(f"mp_context must be 'spawn' or 'forkserver', got {mp_context!r}")
        self.n_workers, self.mp_context, self.start_timeout_s = n, mp_context, start_timeout_s
        # Batch: a second frame waits in each worker's pipe, so no worker idles while a result
        # travels back. Real time: one, since a queued frame would only age.
        drop = bool(kwargs.get("drop_stale", False))
        self.n_prefetch = (1 if drop else 2) if n_prefetch is None else int(n_prefetch)
        if self.n_prefetch < 1:
            raise ValueError(f"n_prefetch must be >= 1, got {n_prefetch!r}")
        in_flight = n * (self.n_prefetch + (0 if drop else 1))
        in_flight = in_flight if max_in_flight is None else max_in_flight
        super().__init__(localizer, bins, max_in_flight=in_flight, **kwargs)
        self.processes: list[Any] = []
        self._conns: list[Any] = []

    def start(self) -> ProcessExecutor:
        """Start the workers and wait until each has built its localizer (idempotent)."""
        try:
            super().start()
        except BaseException:
            self.close()
            raise
        return self

    def _make_threads(self) -> list[threading.Thread]:
        self._spawn_workers()
        return [self.named_thread(self._dispatch, f"proc{i}", i) for i in range(self.n_workers)]

    def _spawn_workers(self) -> None:
        ctx = mp.get_context(self.mp_context)
        blob = pickle.dumps(self.localizer)  # fails here, clearly, if the localizer cannot
        n_threads = 1 if not self.cv2_threads else self.cv2_threads
        for i in range(self.n_workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_process_worker, args=(child, blob, n_threads),
                               name=f"{THREAD_PREFIX}-worker{i}", daemon=True)
            proc.start()
            child.close()  # the parent sees EOF if the worker dies
            self.processes.append(proc)
            self._conns.append(parent)
        deadline = time.monotonic() + self.start_timeout_s
        for conn in self._conns:
            if not conn.poll(max(deadline - time.monotonic(), 0.0)):
                raise TimeoutError(f"worker processes not ready within {self.start_timeout_s} s")
            try:
                tag, exc = conn.recv()
            except EOFError:
                tag, exc = "died", "it exited during start-up (see its stderr)"
            if tag != "ready":
                raise RuntimeError(f"a worker process failed to build the localizer: {exc!r}")

    def _try_take(self) -> tuple[int, Job] | None:
        """A waiting frame if there is one and room for it, without blocking."""
        with self._cond:
            if self._stop.is_set() or self._error is not None:
                return None
            if self._pending and self._room(pending=False):
                self._n_taken += 1
                self._cond.notify_all()
                return self._n_taken - 1, self._pending.popleft()
            return None

    def _dispatch(self, i: int) -> None:
        """Keep up to ``n_prefetch`` frames queued at worker ``i`` and deliver its answers."""
        conn, proc = self._conns[i], self.processes[i]
        sent: dict[int, Job] = {}
        try:
            while not self._stop.is_set():
                while len(sent) < self.n_prefetch:  # the next frame waits in the pipe
                    taken = self._take() if not sent else self._try_take()
                    if taken is None:
                        break
                    seq, job = taken
                    # counted as sent first: if the worker is already dead the send fails with
                    # OSError, and the frame must be failed below rather than lost
                    sent[seq] = job
                    try:
                        conn.send((seq, job.frame, dict(job.kwargs)))
                    except (EOFError, OSError):
                        raise
                    except Exception as exc:  # e.g. the frame cannot be pickled
                        del sent[seq]
                        self._fail(seq, job, "send", exc)
                if not sent:
                    return  # input ended, stopping, or an earlier frame failed
                if not conn.poll(POLL_S):
                    if not proc.is_alive() and not conn.poll():  # died without a word
                        raise EOFError(f"no answer from exited worker {proc.name}")
                    continue
                seq, tag, payload = conn.recv()
                job = sent.pop(seq)
                if tag == "ok":
                    self._deliver(seq, FrameResult(job.index, payload, job.arrival_s,
                                                   time.perf_counter()))
                else:
                    self._fail(seq, job, tag, payload)
        except (EOFError, OSError) as exc:  # the worker died (killed, out of memory...)
            died = RuntimeError(f"worker process {proc.name} died (exit code "
                                f"{proc.exitcode}): {exc!r}")
            for seq, job in sent.items():
                self._fail(seq, job, "worker", died)

    def close(self) -> None:
        """Stop the dispatcher threads, then every worker process (terminated if it lingers)."""
        super().close()
        self._stop_workers()

    def _stop_workers(self) -> None:
        if not self._conns:  # never started, or already stopped
            return
        for conn in self._conns:
            try:
                conn.send(None)
            except (OSError, ValueError):
                pass  # already gone
        deadline = time.monotonic() + self.join_timeout_s
        for proc, conn in zip(self.processes, self._conns, strict=True):
            while proc.is_alive() and time.monotonic() < deadline:
                _drain(conn)  # a late answer must not block the worker's exit
                proc.join(POLL_S)
        for proc in self.processes:
            if proc.is_alive():  # stuck in a step: it has no result anyone waits for
                proc.terminate()
                proc.join(1.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)
        for conn in self._conns:
            conn.close()
        self._conns = []
