"""Two frames: what the robot believes (through its calibration) and what the image shows."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.envs.episode import draw_params
from needle_gym.envs.observation import OBS_INDEX, OBS_NAMES
from needle_gym.geometry import axis_direction, rigid_transform
from needle_gym_agents.encoder_only import EncoderOnlyAgent
from needle_gym_agents.pd import PDAgent


def test_rigid_transform_known_answers():
    np.testing.assert_allclose(rigid_transform([1.0, 0.0], 90.0, (0.0, 0.0)), [0.0, 1.0],
                               atol=1e-15)  # fmt: skip
    np.testing.assert_allclose(rigid_transform([[2.0, 3.0]], 0.0, (1.0, -1.0)), [[3.0, 2.0]])
    # a rotation turns a direction's angle by the same amount
    d = rigid_transform(axis_direction(30.0), 2.0, (0.0, 0.0))
    np.testing.assert_allclose(d, axis_direction(32.0), atol=1e-15)


def test_calibration_error_is_drawn_with_the_configured_spread():
    base = load_config(calibration={"lateral_std_mm": 1.0, "axial_std_mm": 2.0,
                                    "rotation_std_deg": 0.5})  # fmt: skip
    rng = np.random.default_rng(0)
    draws = [draw_params(lambda m: base, base, rng)[0] for _ in range(4000)]
    offsets = np.array([p.calibration_offset_mm for p in draws])
    rotations = np.array([p.calibration_rotation_deg for p in draws])
    np.testing.assert_allclose(offsets.std(axis=0), [1.0, 2.0], rtol=0.05)
    assert rotations.std() == pytest.approx(0.5, rel=0.05)
    np.testing.assert_allclose(offsets.mean(axis=0), [0.0, 0.0], atol=0.1)


def test_fixing_the_calibration_leaves_the_other_draws_alone():
    base = load_config()
    a, _ = draw_params(lambda m: base, base, np.random.default_rng(3))
    b, _ = draw_params(lambda m: base, base, np.random.default_rng(3),
                       {"calibration_offset_mm": (0.0, 0.0), "calibration_rotation_deg": 0.0})
    assert a.target_depth_mm == b.target_depth_mm and a.insertion_angle_deg == b.insertion_angle_deg
    assert a.calibration_offset_mm != b.calibration_offset_mm


def test_the_robot_s_plan_reaches_the_observation_and_the_localizer_through_the_calibration():
    import gymnasium as gym

    import needle_gym  # noqa: F401

    env = gym.make("NeedleInsert-v0")
    options = {"calibration_offset_mm": (0.5, -1.0), "calibration_rotation_deg": 2.0}
    obs, info = env.reset(seed=0, options=options)
    ep = env.unwrapped.episode
    entry = np.asarray(ep.cfg.geometry.entry_mm)
    expected_entry = rigid_transform(entry, 2.0, (0.5, -1.0))
    got = obs[[OBS_INDEX["planned_entry_x_mm"], OBS_INDEX["planned_entry_y_mm"]]]
    np.testing.assert_allclose(got, expected_entry, atol=1e-4)  # float32
    angle = info["params"]["insertion_angle_deg"]
    assert obs[OBS_INDEX["planned_angle_deg"]] == pytest.approx(angle + 2.0, abs=1e-4)
    assert ep.localizer.reference_angle_deg == pytest.approx(angle + 2.0)
    # the needle itself goes where it goes: the truth is not moved by the robot's belief
    np.testing.assert_allclose(info["true_tip_mm"], entry)


def test_encoder_only_tip_is_the_plan_plus_the_depth():
    gains = PDAgent.from_config("velocity").gains
    agent = EncoderOnlyAgent(gains)
    obs = np.zeros(len(OBS_NAMES))
    u = axis_direction(30.0)
    entry, depth = np.array([4.0, 4.0]), 10.0
    target = entry + 12.5 * u + 3.0 * np.array([-u[1], u[0]])  # 12.5 mm along, 3 mm aside
    for name, value in {"planned_entry_x_mm": entry[0], "planned_entry_y_mm": entry[1],
                        "planned_angle_deg": 30.0, "depth_mm": depth, "target_x_mm": target[0],
                        "target_y_mm": target[1], "speed_mm_s": 1.0}.items():  # fmt: skip
        obs[OBS_INDEX[name]] = value
    # the along-axis error is 12.5 - 10 mm whatever the image says of the needle
    assert agent.command(obs[None])[0] == pytest.approx(gains.kp * 2.5 - gains.kd * 1.0)
    obs[OBS_INDEX["tip_x_mm"]] = 99.0  # the needle in the image: ignored
    assert agent.command(obs[None])[0] == pytest.approx(gains.kp * 2.5 - gains.kd * 1.0)


def test_oracle_tip_sensing_feeds_the_kalman_filter_the_truth():
    import gymnasium as gym

    import needle_gym  # noqa: F401

    env = gym.make("NeedleInsert-v0", env={"tip_sensing": "oracle", "latency_frames": 0})
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_, info = env.step(np.array([0.8], np.float32))
        assert obs[OBS_INDEX["detected"]] == 1.0  # the oracle always measures
    # with exact measurements the filter converges onto the true tip
    assert info["tip_estimate_error_mm"] < 0.1  # the localizer on the same frames: 0.1-0.3 mm
