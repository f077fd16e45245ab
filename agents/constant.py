"""A blind controller: the same action at every step, whatever it observes.

The reference a benchmark needs to be meaningful: a task that a constant action solves does not
rank controllers (``needle-gym sweep-constant`` measures it). Benchmark name ``constant:VALUE``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class ConstantAgent:
    """Always the action ``value`` (in the env's [-1, 1] scale).

    Args:
        value: the action, a finite number in [-1, 1].
    """

    def __init__(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and -1.0 <= value <= 1.0):
            raise ValueError(f"constant action must be a finite number in [-1, 1], got {value!r}")
        self.value = value

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:  # fmt: skip
        """The stable-baselines3 predictor interface: ``(action, state)``, ``(1,)`` for one
        observation and ``(n, 1)`` for a batch of ``n``."""
        obs = observation["state"] if isinstance(observation, dict) else observation
        shape = (1,) if np.ndim(obs) <= 1 else (len(obs), 1)
        return np.full(shape, self.value, dtype=np.float32), None
