"""The environment's speed: steps per second of one env and of two async envs, stage times.

    result = measure_speed(steps=400, rounds=3)
    result["steps_per_s"], result["vec2_ratio"], result["stage_ms"]["render"]

A measurement, not a test: the figures depend on the machine (``needle-gym benchmark --speed``
prints them).
"""

from __future__ import annotations

import time
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.envs.observation import image_observation
from needle_gym.envs.vector import make_vec
from needle_gym.progress import with_progress
from needle_gym.registry import make_agent

# The figures of :func:`measure_speed` that a table shows, in order (then the stage times).
SPEED_FIGURES = (
    "steps_per_s",
    "steps_per_s_vec2",
    "vec2_ratio",
    "steps_per_s_vec2_plain",
    "vec2_plain_ratio",
    "reset_ms",
)


def vec_steps_per_s(venv: gym.vector.VectorEnv, agent: Any, seed: int, steps: int) -> float:
    """Environment steps per second of a vector env driven by ``agent`` (after a warm-up).

    Args:
        venv: The vector env; it is closed on return.
        agent: Anything with ``predict(obs) -> (action, state)``.
        seed: The reset seed.
        steps: Timed steps per env.

    Returns:
        Steps per second summed over the envs.
    """
    obs, _ = venv.reset(seed=seed)
    for _ in range(10):  # the workers' first frames build their renderers' caches
        obs, *_ = venv.step(agent.predict(obs)[0])
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, *_ = venv.step(agent.predict(obs)[0])
    rate = venv.num_envs * steps / (time.perf_counter() - t0)
    venv.close()
    return rate


def single_steps_per_s(
    env: gym.Env, agent: Any, obs: np.ndarray, steps: int, stage: dict[str, list[float]]
) -> tuple[float, np.ndarray]:
    """Steps per second of one env driven by ``agent`` (resets included).

    Args:
        env: The env, already reset.
        agent: Anything with ``predict(obs) -> (action, state)``.
        obs: The current observation of ``env``.
        steps: Timed steps.
        stage: Per-stage times (ms) of every step are appended here, by stage name.

    Returns:
        The rate and the last observation.
    """
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
        for k, v in info["stage_ms"].items():
            stage.setdefault(k, []).append(v)
        if term or trunc:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0), obs


def measure_speed(
    *,
    control_mode: str = "velocity",
    seed: int = 0,
    steps: int = 400,
    rounds: int = 3,
    medium: str = "gelatin",
    progress: bool = True,
) -> dict[str, Any]:
    """Environment steps per second: one env with the full image loop, and two async envs.

    ``steps_per_s_vec2`` uses :func:`needle_gym.envs.vector.make_vec` (AsyncVectorEnv with workers
    that wait hot between steps), ``steps_per_s_vec2_plain`` gymnasium's ``make_vec`` as is.
    The three are measured in turn, ``rounds`` times; each figure is the median over the
    rounds and each ratio the median of the rounds' own ratios (the machine's speed drifts, so
    a ratio compares measurements taken seconds apart). ``reset_ms``: the median wall time of
    20 unseeded resets of the warm single env. Sets OpenCV to one thread, as the envs run.

    Args:
        control_mode: The env's control mode (the PD agent drives it).
        seed: The reset seed of the envs.
        steps: Timed steps per env per round.
        rounds: Rounds of the three measurements.
        medium: The medium preset.
        progress: Show a progress bar on stderr.

    Returns:
        The figures of :data:`SPEED_FIGURES`, ``rounds`` (single, hot, plain rates per round)
        and ``stage_ms`` (median per-stage times of the single env).
    """
    cv2.setNumThreads(1)
    agent = make_agent("pd", control_mode)
    kwargs = {"medium": medium, "control_mode": control_mode}
    env = gym.make("NeedleInsert-v0", env={"info_stage_ms": True}, **kwargs)  # timed stages
    obs, _ = env.reset(seed=seed)
    stage: dict[str, list[float]] = {}
    measured: list[tuple[float, float, float]] = []
    for _ in with_progress(range(rounds), desc="speed rounds", disable=not progress):
        single, obs = single_steps_per_s(env, agent, obs, steps, stage)
        hot = vec_steps_per_s(make_vec(2, **kwargs), agent, seed, steps)
        plain = vec_steps_per_s(
            gym.make_vec("NeedleInsert-v0", 2, vectorization_mode="async", **kwargs),
            agent, seed, steps,
        )  # fmt: skip
        measured.append((single, hot, plain))
    reset_ms = []
    for _ in range(20):  # warm by now; unseeded, each draws a new episode as in training
        t1 = time.perf_counter()
        env.reset()
        reset_ms.append((time.perf_counter() - t1) * 1e3)
    env.close()
    # a frame as the agent would see it, through the API
    frame = gym.make("NeedleInsert-v0", obs_mode="image", **kwargs).reset(seed=seed)[0][:, :, 0]
    r = np.array(measured)
    return {
        "steps_per_s": float(np.median(r[:, 0])),
        "steps_per_s_vec2": float(np.median(r[:, 1])),
        "vec2_ratio": float(np.median(r[:, 1] / r[:, 0])),
        "steps_per_s_vec2_plain": float(np.median(r[:, 2])),
        "vec2_plain_ratio": float(np.median(r[:, 2] / r[:, 0])),
        "rounds": [[round(float(x), 1) for x in row] for row in measured],
        "stage_ms": {k: float(np.median(v)) for k, v in stage.items()},
        "reset_ms": float(np.median(reset_ms)),
        "image_obs_ms": image_obs_ms(frame),
    }


IMAGE_OBS_SIZES = ((84, 84), (128, 128))  # [width, height]: the usual CNN policy inputs


def image_obs_ms(frame: np.ndarray, sizes=IMAGE_OBS_SIZES, repeats: int = 200) -> dict[str, float]:
    """Median milliseconds to make the image observation of ``frame`` at each size, per step.

    The cost that ``env.image_obs_size_px`` adds to a step (once per frame); ``native`` is the
    frame's own size (a view, no resize).
    """
    cases = {"native": frame.shape[:2], **{f"{w}x{h}": (h, w) for w, h in sizes}}
    out = {}
    for name, shape in cases.items():
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            image_observation(frame, shape)
            times.append((time.perf_counter() - t0) * 1e3)
        out[name] = float(np.median(times))
    return out


def sensing_speed(
    sensing: str,
    *,
    control_mode: str = "velocity",
    seed: int = 0,
    steps: int = 2000,
    rounds: int = 3,
    scenario: str = "default",
    progress: bool = True,
) -> dict[str, Any]:
    """One env's steps per second with ``sensing`` and with the image loop, in the same run.

    The two are measured in turn, ``rounds`` times (the machine's speed drifts: a ratio compares
    measurements seconds apart), PD-driven, resets included (episodes end and restart), in
    ``scenario``. Returns ``steps_per_s`` (``sensing``), ``steps_per_s_image``, ``ratio`` (the
    median of the rounds' ratios), ``rounds`` and ``reset_ms`` (median, ``sensing``).
    """
    cv2.setNumThreads(1)
    agent = make_agent("pd", control_mode)

    def rate(mode: str, n: int) -> tuple[float, list[float]]:
        env = gym.make("NeedleInsert-v0", scenario=scenario, control_mode=control_mode,
                       env={"sensing": mode})  # fmt: skip
        obs, _ = env.reset(seed=seed)
        resets, t0 = [], time.perf_counter()
        for _ in range(n):
            obs, _, term, trunc, _ = env.step(agent.predict(obs)[0])
            if term or trunc:
                t1 = time.perf_counter()
                obs, _ = env.reset()
                resets.append((time.perf_counter() - t1) * 1e3)
        env.close()
        return n / (time.perf_counter() - t0), resets

    measured, reset_ms = [], []
    for _ in with_progress(range(rounds), desc="speed rounds", disable=not progress):
        fast, resets = rate(sensing, steps)
        image, _ = rate("image", max(200, steps // 10))
        measured.append((fast, image))
        reset_ms += resets
    r = np.array(measured)
    return {"sensing": sensing, "steps_per_s": float(np.median(r[:, 0])),
            "steps_per_s_image": float(np.median(r[:, 1])),
            "ratio": float(np.median(r[:, 0] / r[:, 1])),
            "rounds": [[round(float(x), 1) for x in row] for row in measured],
            "reset_ms": float(np.median(reset_ms)) if reset_ms else None}  # fmt: skip
