"""A blind controller's success: the same action every step, swept over its value.

A task that a constant action solves cannot rank controllers. :func:`constant_action_sweep`
runs the agent ``constant:VALUE`` for each value in each medium, on the same episode
seeds as the benchmark (:func:`~needle_gym.benchmark.episodes.episode_seed`), in worker
processes.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import as_completed
from typing import Any

import gymnasium as gym
import numpy as np

from needle_gym.benchmark.episodes import episode_seed, run_episode
from needle_gym.config import MEDIA
from needle_gym.progress import ProgressReporter
from needle_gym.registry import make_agent
from needle_gym.workers import worker_pool

DEFAULT_CONSTANTS = tuple(round(0.1 * k, 1) for k in range(1, 11))  # 0.1 .. 1.0


def sweep_cell(
    constant: float, medium: str, episodes: int, seed: int, control_mode: str, split: str = "tune"
) -> list[bool]:
    """Success of each of ``episodes`` seeded episodes of the constant action in ``medium``."""
    agent = make_agent(f"constant:{constant!r}", control_mode)
    env = gym.make("NeedleInsert-v0", medium=medium, control_mode=control_mode)
    try:
        return [run_episode(env, agent, episode_seed(seed, medium, i, split)).success
                for i in range(episodes)]  # fmt: skip
    finally:
        env.close()


def constant_action_sweep(
    constants: Sequence[float] = DEFAULT_CONSTANTS,
    media: Sequence[str] = MEDIA,
    episodes: int = 20,
    *,
    seed: int = 0,
    control_mode: str = "velocity",
    workers: int = 2,
    progress: bool = True,
    split: str = "tune",
) -> dict[str, Any]:
    """Success rate of each constant action in each medium.

    Args:
        constants: The actions, each in [-1, 1].
        media: The medium presets.
        episodes: Episodes per constant and medium.
        seed: The benchmark seed of the episodes (the same episodes for every constant).
        control_mode: ``velocity`` or ``force``.
        workers: Worker processes (1: in this process).
        progress: A progress bar over the (constant, medium) cells on stderr.
        split: The seed stream (a screen: ``tune``).

    Returns:
        ``constants``, ``media``, ``episodes``, ``success_rate`` (constant -> medium -> rate,
        plus ``overall``) and ``max_success_rate`` (the best constant's overall rate).
    """
    if episodes < 1 or workers < 1:
        raise ValueError(f"episodes and workers must be at least 1, got {episodes}, {workers}")
    cells = [(float(c), m) for c in constants for m in media]
    results: dict[tuple[float, str], list[bool]] = {}
    bar = ProgressReporter(len(cells), desc="constant x medium", unit="cells", disable=not progress)
    if workers == 1:
        for c, m in cells:
            results[(c, m)] = sweep_cell(c, m, episodes, seed, control_mode, split)
            bar.advance()
    else:
        with worker_pool(workers) as pool:
            futures = {pool.submit(sweep_cell, c, m, episodes, seed, control_mode, split): (c, m)
                       for c, m in cells}  # fmt: skip
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.advance()
    bar.close()
    rates: dict[str, dict[str, float]] = {}
    for c in dict.fromkeys(float(c) for c in constants):
        row = {m: float(np.mean(results[(c, m)])) for m in media}
        row["overall"] = float(np.mean([s for m in media for s in results[(c, m)]]))
        rates[f"{c:g}"] = row
    return {
        "constants": [float(c) for c in constants],
        "media": list(media),
        "episodes": episodes,
        "split": split,
        "seed": seed,
        "control_mode": control_mode,
        "success_rate": rates,
        "max_success_rate": max(row["overall"] for row in rates.values()),
    }
