"""Worker processes of one core each, shared by the benchmark's ``processes`` backend and the
surrogate fit's recording."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

import cv2


def default_workers() -> int:
    """One worker per core this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def worker_pool(n: int) -> ProcessPoolExecutor:
    """``n`` spawned worker processes that end when this process does (shared by the
    ``processes`` backend and the surrogate fit's recording)."""
    # fork would copy this process's OpenCV and BLAS thread pools half-initialised; spawn starts
    # clean workers, which import the env once and keep it
    return ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_start_worker, initargs=(os.getpid(),))


def _start_worker(parent_pid: int) -> None:
    """A worker is one core's share: OpenCV on one thread (its default, a thread per core in
    every worker, oversubscribes the cores; the records do not depend on it), and a watchdog."""
    cv2.setNumThreads(1)
    _exit_with_parent(parent_pid)


def _exit_with_parent(parent_pid: int) -> None:
    """A worker's watchdog: when the benchmark that started it is gone (killed by a signal,
    so that it could not shut its pool down), the worker ends too instead of running on."""

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
