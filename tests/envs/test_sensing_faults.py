"""Sensing faults: lost frames, localizer misses and a latency drawn per episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.envs.observation import STATE_ENTRIES

NAMES = [e.name for e in STATE_ENTRIES]

DETECTED = NAMES.index("detected")
TIP_X = NAMES.index("tip_x_mm")


def _run(steps: int = 30, seed: int = 0, **env_cfg):
    env = gym.make("NeedleInsert-v0", medium="gelatin", env=env_cfg)
    obs, info = env.reset(seed=seed, options={"misalignment": False})
    out = [(obs, info)]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(np.array([0.6], np.float32))
        out.append((obs, info))
        if term or trunc:
            break
    env.close()
    return out


def test_without_faults_the_needle_is_detected():
    steps = _run()
    assert np.mean([info["detected"] for _, info in steps[20:]]) > 0.8  # past 5 mm


def test_every_frame_lost_means_no_detection_and_the_reset_image_stays():
    env = gym.make("NeedleInsert-v0", medium="gelatin", obs_mode="both",
                   env={"frame_drop_prob": 1.0})  # fmt: skip
    obs, _ = env.reset(seed=0)
    first = obs["image"].copy()
    for _ in range(15):
        obs, _, _, _, info = env.step(np.array([0.6], np.float32))
        assert not info["detected"] and info["localizer"]["reason"] == "frame lost"
        assert np.all(np.isfinite(obs["state"]))
    assert np.array_equal(obs["image"], first)
    # the tracker predicted on the encoder: it moved with the needle, though nothing was seen
    assert info["tip_estimate_error_mm"] < 5.0
    env.close()


def test_every_detection_discarded_is_a_miss_with_its_reason():
    infos = [info for _, info in _run(30, localizer_miss_prob=1.0)[1:]]
    assert not any(info["detected"] for info in infos)
    discarded = ["discarded" in info["localizer"]["reason"] for info in infos]
    assert np.mean(discarded[20:]) > 0.8  # past 5 mm the localizer found it: then discarded


def test_fault_rates_are_what_was_asked():
    steps = _run(60, frame_drop_prob=0.5)
    lost = [info["localizer"]["reason"] == "frame lost" for _, info in steps[1:]]
    assert 0.3 < np.mean(lost) < 0.7


def test_faults_do_not_change_the_physics_or_the_frames_that_arrive():
    """The faults draw from their own stream: the truth is the same with and without them."""
    clean, faulty = _run(25, seed=4), _run(25, seed=4, localizer_miss_prob=0.5)
    n = min(len(clean), len(faulty))
    # same actions, so the physics is identical step by step
    for (_, a), (_, b) in zip(clean[:n], faulty[:n], strict=True):
        assert np.array_equal(a["true_tip_mm"], b["true_tip_mm"])


@pytest.mark.parametrize("spread", [0, 2])
def test_the_latency_is_drawn_per_episode_in_its_range(spread):
    env = gym.make("NeedleInsert-v0", env={"latency_frames": 2, "latency_spread_frames": spread})
    drawn = set()
    for seed in range(30):
        _, info = env.reset(seed=seed)
        drawn.add(info["params"]["latency_frames"])
        assert env.unwrapped.episode.cfg.env.latency_frames == info["params"]["latency_frames"]
    assert drawn == set(range(2, 3 + spread))
    env.close()


def test_the_observation_is_as_old_as_the_drawn_latency():
    """With latency L the tip estimate observed at step k is the one made at step k - L."""
    env = gym.make("NeedleInsert-v0", medium="gelatin", env={"latency_frames": 3})
    obs, _ = env.reset(seed=2)
    observed, made = [obs[TIP_X]], [env.unwrapped.episode.estimate.position_mm[0]]
    for _ in range(12):
        obs, *_ = env.step(np.array([0.8], np.float32))
        observed.append(obs[TIP_X])
        made.append(env.unwrapped.episode.estimate.position_mm[0])
    np.testing.assert_allclose(observed[3:], np.float32(made[:-3]), rtol=1e-6)
    env.close()
