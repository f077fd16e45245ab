"""Seeded episodes of an agent in the env, what each leaves behind, and their summary.

    agent = make_agent("pd", "velocity")  # needle_gym.registry
    logs = run_episodes(agent, media=("gelatin", "agar"), episodes=8, seed=0)
    table = summarize_by_medium(logs)  # one row per medium, plus "overall"

The episode of medium ``m`` numbered ``i`` is seeded with :func:`episode_seed`, so a medium's
episodes are the same whichever other media run with it.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.benchmark.statistics import wilson_interval
from needle_gym.config import MEDIA
from needle_gym.progress import ProgressReporter
from needle_gym.seeds import split_seed

# The figures of a summary, in the report's column order.
METRICS = (
    "success_rate",
    "success_ci95",
    "final_error_mm_median",
    "final_error_mm_p95",
    "tracking_rmse_mm",
    "time_to_target_s_median",
    "peak_force_n_median",
    "misaligned_frames",
    "episodes",
)


@dataclass
class EpisodeLog:
    """What one episode leaves for the report: one entry per step in each list.

    Attributes:
        medium: The medium preset of the episode.
        success: Whether the episode ended in success.
        failure: The failure cause, or None.
        tolerance_mm: The task's tolerance on the tip-to-target distance.
        time_s: Simulated time after each step.
        target_distance_mm: True tip to true target distance.
        tip_estimate_error_mm: Kalman estimate to true tip distance.
        localizer_error_mm: Localizer tip to true tip distance (NaN when not detected).
        misaligned: Whether the needle was out of the image plane.
        depth_mm: Insertion depth from the encoder.
        force_n: Applied force along the axis.
        frames: Rendered frames (only when recorded).
    """

    medium: str
    success: bool
    failure: str | None
    tolerance_mm: float
    time_s: list[float] = field(default_factory=list)
    target_distance_mm: list[float] = field(default_factory=list)
    tip_estimate_error_mm: list[float] = field(default_factory=list)
    localizer_error_mm: list[float] = field(default_factory=list)
    misaligned: list[bool] = field(default_factory=list)
    depth_mm: list[float] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def time_to_target_s(self) -> float:
        """First time the tip came within the task's tolerance of the target (NaN if never)."""
        pairs = zip(self.time_s, self.target_distance_mm, strict=True)
        hits = [t for t, e in pairs if e <= self.tolerance_mm]
        return hits[0] if hits else float("nan")


def play(env: gym.Env, agent: Any, seed: int) -> Iterator[dict[str, Any]]:
    """One deterministic episode of ``agent`` in ``env`` from ``reset(seed=seed)``: yields the
    reset's info, then every step's info until the episode ends (the env is in that step's state
    while the caller looks, so it may also render it). An agent with a ``reset()`` (one that
    keeps an episode's history) has it called first."""
    if callable(getattr(agent, "reset", None)):
        agent.reset()
    obs, info = env.reset(seed=seed)
    yield info
    done = False
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        yield info


def run_episode(env: gym.Env, agent: Any, seed: int, record: bool = False) -> EpisodeLog:
    """Run one deterministic episode of ``agent`` in ``env`` from ``reset(seed=seed)``.

    Args:
        env: A NeedleInsert-v0 env (with ``render_mode="rgb_array"`` if ``record``).
        agent: Anything with ``predict(obs, deterministic=True) -> (action, state)``.
        seed: The reset seed.
        record: Keep every step's rendered frame in the log.

    Returns:
        The episode's log.
    """
    steps = play(env, agent, seed)
    info = next(steps)
    tolerance = env.unwrapped.base_config.env.tolerance_mm
    log = EpisodeLog(info["params"]["medium"], False, None, tolerance)
    for info in steps:
        loc = info["localizer"]
        log.time_s.append(info["time_s"])
        log.target_distance_mm.append(info["target_distance_mm"])
        log.tip_estimate_error_mm.append(info["tip_estimate_error_mm"])
        raw = np.nan
        if loc["detected"]:
            raw = float(np.linalg.norm(loc["tip_mm"] - info["true_tip_mm"]))
        log.localizer_error_mm.append(raw)
        log.misaligned.append(info["misaligned"])
        log.depth_mm.append(info["depth_mm"])
        log.force_n.append(info["forces_n"].get("applied_n", 0.0))
        if record:
            log.frames.append(env.render())
    log.success, log.failure = bool(info["is_success"]), info["failure"]
    return log


MEDIUM_EPISODES = 1000  # episodes a medium's run may hold: the next medium's start after


def episode_seed(seed: int, medium: str, index: int, split: str = "tune") -> int:
    """The reset seed of episode ``index`` of ``medium`` in block ``seed`` of ``split``.

    Raises:
        ValueError: an index beyond :data:`MEDIUM_EPISODES` (or see
            :func:`~needle_gym.seeds.split_seed`).
    """
    if not 0 <= index < MEDIUM_EPISODES:
        raise ValueError(f"episode index {index}: expected 0..{MEDIUM_EPISODES - 1}")
    return split_seed(split, seed, MEDIUM_EPISODES * MEDIA.index(medium) + index)


def run_episodes(
    agent: Any,
    media: Sequence[str] = MEDIA,
    episodes: int = 8,
    *,
    seed: int = 0,
    control_mode: str = "velocity",
    record_first: bool = False,
    progress: bool = True,
    env_overrides: Mapping[str, Any] | None = None,
    split: str = "tune",
) -> dict[str, list[EpisodeLog]]:
    """Run ``episodes`` seeded episodes of ``agent`` in each medium.

    Args:
        agent: Anything with ``predict(obs, deterministic=True)`` (see
            :func:`needle_gym.registry.make_agent`).
        media: The medium presets, in order.
        episodes: Episodes per medium.
        seed: The block of seeds within ``split`` (see :func:`episode_seed`).
        control_mode: The env's control mode.
        record_first: Keep the frames of the first episode of the first medium.
        progress: Show a progress bar on stderr.
        env_overrides: Values of the env's ``env`` config section, e.g. ``{"tip_sensing":
            "oracle"}``.
        split: The seed stream (``tune`` unless the run is a reported one).

    Returns:
        The logs per medium, in the order of ``media``.
    """
    logs_by_medium: dict[str, list[EpisodeLog]] = {}
    bar = ProgressReporter(len(media) * episodes, desc="episodes", unit="episodes",
                           disable=not progress)  # fmt: skip
    for medium in media:
        env = gym.make("NeedleInsert-v0", medium=medium, control_mode=control_mode,
                       render_mode="rgb_array", env=dict(env_overrides or {}))  # fmt: skip
        logs = []
        for i in range(episodes):
            record = record_first and medium == media[0] and i == 0
            logs.append(run_episode(env, agent, episode_seed(seed, medium, i, split), record))
            bar.advance()
        env.close()
        logs_by_medium[medium] = logs
    bar.close()
    return logs_by_medium


def summarize(logs: Sequence[EpisodeLog]) -> dict[str, float]:
    """The report's figures (:data:`METRICS`) over a set of episodes.

    ``success_ci95`` is the Wilson 95 % interval of the success rate; ``tracking_rmse_mm``
    pools the in-plane steps of all episodes; ``time_to_target_s_median`` is over the episodes
    that reached the target (None if none did).
    """
    final = np.array([lg.target_distance_mm[-1] for lg in logs])
    inplane = np.concatenate([
        np.asarray(lg.tip_estimate_error_mm)[~np.asarray(lg.misaligned, dtype=bool)]
        for lg in logs
    ])  # fmt: skip
    ttt = np.array([lg.time_to_target_s for lg in logs])
    return {
        "success_rate": float(np.mean([lg.success for lg in logs])),
        "success_ci95": list(wilson_interval(sum(lg.success for lg in logs), len(logs))),
        "final_error_mm_median": float(np.median(final)),
        "final_error_mm_p95": float(np.percentile(final, 95)),
        "tracking_rmse_mm": float(np.sqrt(np.mean(inplane**2))) if inplane.size else float("nan"),
        "time_to_target_s_median": float(np.nanmedian(ttt)) if np.isfinite(ttt).any() else None,
        "peak_force_n_median": float(np.median([max(np.abs(lg.force_n)) for lg in logs])),
        "misaligned_frames": int(sum(sum(lg.misaligned) for lg in logs)),
        "episodes": len(logs),
    }


def summarize_by_medium(
    logs_by_medium: Mapping[str, Sequence[EpisodeLog]],
) -> dict[str, dict[str, float]]:
    """:func:`summarize` per medium, then over all episodes under the key ``"overall"``."""
    table = {m: summarize(logs) for m, logs in logs_by_medium.items()}
    table["overall"] = summarize([lg for logs in logs_by_medium.values() for lg in logs])
    return table
