"""sensing=oracle: the truth plus noise into the same trackers, without the image loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401


def _episode(steps: int = 40, seed: int = 0, render_mode: str | None = None, **env_cfg):
    env = gym.make("NeedleInsert-v0", medium="gelatin", render_mode=render_mode, env=env_cfg)
    _, info = env.reset(seed=seed)
    infos = [info]
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.array([0.5], np.float32))
        infos.append(info)
        if term or trunc:
            break
    return env, infos


def test_the_oracle_makes_no_frame_and_measures_the_true_tip():
    env, infos = _episode(sensing="oracle")
    assert env.unwrapped.episode.frame is None and env.unwrapped.episode.renderer is None
    for info in infos:
        assert info["detected"]
        np.testing.assert_allclose(info["localizer"]["tip_mm"], info["true_tip_mm"], atol=1e-9)
    assert infos[-1]["tip_estimate_error_mm"] < 0.15  # the Kalman filter on the truth
    env.close()


def test_the_oracle_noise_has_the_configured_spread():
    env, infos = _episode(60, sensing="oracle", oracle_noise_mm=0.5)
    err = np.array([i["localizer"]["tip_mm"] - i["true_tip_mm"] for i in infos])
    assert 0.35 < err.std() < 0.65 and abs(err.mean()) < 0.2
    env.close()


def test_the_physics_is_the_image_loop_s_for_the_same_actions():
    _, image = _episode(20, seed=5)
    _, oracle = _episode(20, seed=5, sensing="oracle")
    for a, b in zip(image, oracle, strict=True):
        assert np.array_equal(a["true_tip_mm"], b["true_tip_mm"])
        assert np.array_equal(a["true_target_mm"], b["true_target_mm"])


def test_faults_still_apply_without_the_image():
    _, infos = _episode(30, sensing="oracle", frame_drop_prob=1.0)
    assert not any(i["detected"] for i in infos[1:])


def test_render_still_draws_the_frame_for_a_person():
    env, _ = _episode(5, render_mode="rgb_array", sensing="oracle")
    rgb = env.render()
    assert rgb.shape == (480, 640, 3) and rgb.std() > 5
    env.close()


def test_an_image_observation_needs_the_image_loop():
    with pytest.raises(ValueError, match="obs_mode='state'"):
        gym.make("NeedleInsert-v0", obs_mode="image", env={"sensing": "oracle"})
