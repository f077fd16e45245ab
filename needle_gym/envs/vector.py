"""Parallel NeedleInsert-v0 environments: gymnasium's AsyncVectorEnv with hot-waiting workers.

Why a worker of our own: in lockstep, each worker waits for the slowest one and for the main
process between steps. A worker blocked on its pipe lets its CPU go idle, and on small virtual
machines an idled CPU comes back with cold caches, and the next step of the same environment
runs slower after a short sleep than after a busy wait of the same length
(``needle-gym benchmark --speed`` measures both vector variants).
:func:`hot_wait_worker` polls its pipe for up to ``wait_s`` before blocking, yielding the CPU on
every poll so the main process still gets it; after ``wait_s`` (e.g. while a learner updates its
policy) it blocks as usual, so the cost is bounded by ``wait_s`` of spinning per pause. It pays
where each worker has a core of its own; with more workers than free cores the spinning takes
time from the others.

Everything else is gymnasium's own worker (``_async_worker``): the same commands, autoreset,
shared memory and error handling. Use :func:`make_vec`, or pass the worker yourself::

    venv = gym.make_vec("NeedleInsert-v0", 2, vectorization_mode="async",
                        vector_kwargs={"worker": functools.partial(hot_wait_worker, 0.005)})
"""

from __future__ import annotations

import functools
import math
import os
import time
import warnings
from typing import Any

import gymnasium as gym
from gymnasium.vector import AsyncVectorEnv

from needle_gym import ENV_ID

try:  # gymnasium's own worker loop (private, but the documented model for custom workers)
    from gymnasium.vector.async_vector_env import _async_worker
except ImportError:  # pragma: no cover - a gymnasium without it: plain workers
    _async_worker = None

# longer than a reset (``needle-gym benchmark --speed`` times one), so that a partner's reset
# does not cool a worker
HOT_WAIT_S = 0.03


class HotWaitPipe:
    """A worker's end of its pipe whose ``recv`` busy-polls for up to ``wait_s`` first."""

    def __init__(self, pipe: Any, wait_s: float) -> None:
        self._pipe = pipe
        self._wait_s = wait_s

    def recv(self) -> Any:
        deadline = time.perf_counter() + self._wait_s
        while not self._pipe.poll(0) and time.perf_counter() < deadline:
            os.sched_yield()  # a runnable main process takes the CPU
        return self._pipe.recv()

    def __getattr__(self, name: str) -> Any:  # send, close, ...: the pipe's own
        return getattr(self._pipe, name)


def hot_wait_worker(wait_s: float, index: int, env_fn: Any, pipe: Any, parent_pipe: Any,
                    *rest: Any) -> None:
    """gymnasium's AsyncVectorEnv worker, on a pipe that waits hot for ``wait_s`` seconds.

    Bind ``wait_s`` with :func:`functools.partial`; the remaining arguments are gymnasium's.
    """
    _async_worker(index, env_fn, HotWaitPipe(pipe, wait_s), parent_pipe, *rest)


def make_vec(
    num_envs: int = 2, *, hot_wait_s: float = HOT_WAIT_S,
    vector_kwargs: dict[str, Any] | None = None, **env_kwargs: Any,
) -> AsyncVectorEnv:
    """``num_envs`` NeedleInsert-v0 environments in subprocesses, with hot-waiting workers.

    Args:
        num_envs: environments (one process each; at most the number of cores is sensible).
        hot_wait_s: seconds a worker busy-polls for its next command before blocking
            (0 gives gymnasium's plain blocking worker).
        vector_kwargs: more AsyncVectorEnv arguments (e.g. ``autoreset_mode``).
        **env_kwargs: the environment's keyword arguments (``medium``, ``control_mode``, ...).

    Raises:
        ValueError: ``num_envs`` below 1, or ``hot_wait_s`` negative or not finite.
    """
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs={num_envs!r}: expected an integer >= 1")
    if not (isinstance(hot_wait_s, int | float) and math.isfinite(hot_wait_s) and hot_wait_s >= 0):
        raise ValueError(f"hot_wait_s={hot_wait_s!r}: expected a finite number >= 0")
    kwargs = dict(vector_kwargs or {})
    if hot_wait_s > 0 and _async_worker is None:
        warnings.warn("this gymnasium has no _async_worker: plain blocking workers", stacklevel=2)
    elif hot_wait_s > 0:
        kwargs.setdefault("worker", functools.partial(hot_wait_worker, float(hot_wait_s)))
    return gym.make_vec(ENV_ID, num_envs, vectorization_mode="async", vector_kwargs=kwargs,
                        **env_kwargs)
