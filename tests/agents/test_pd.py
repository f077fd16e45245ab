"""PD baseline: sign, clamping, derivative on the measurement, retraction, batching, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from needle_gym.config import CONTROL_MODES
from needle_gym.envs.observation import OBS_NAMES
from needle_gym_agents.encoder_only import EncoderOnlyAgent
from needle_gym_agents.pd import IDX, PDAgent, PDConfig, PDGains, load_pd_config


def obs(tip=(10.0, 5.0), target=(20.0, 5.0), v=(0.0, 0.0), angle=0.0, depth=5.0, retract=0):
    o = np.zeros(len(OBS_NAMES), np.float32)
    o[[IDX["tip_x_mm"], IDX["tip_y_mm"]]] = tip
    o[[IDX["target_x_mm"], IDX["target_y_mm"]]] = target
    o[[IDX["tip_vx_mm_s"], IDX["tip_vy_mm_s"]]] = v
    o[IDX["angle_deg"]] = angle
    o[IDX["depth_mm"]] = depth
    o[IDX["retracting"]] = retract
    return o


def test_one_set_of_gains_per_control_mode():
    assert tuple(f.name for f in dataclasses.fields(PDConfig)) == CONTROL_MODES
    for mode in CONTROL_MODES:
        assert PDAgent.from_config(mode).gains == getattr(load_pd_config(), mode)
    with pytest.raises(ValueError, match="control_mode='torque'"):
        PDAgent.from_config("torque")


def test_proportional_action_along_the_axis():
    agent = PDAgent(PDGains(kp=0.5, kd=0.0, limit=10.0))
    action, state = agent.predict(obs(tip=(18.0, 5.0)))
    assert state is None and action.shape == (1,) and action.dtype == np.float32
    assert action[0] == pytest.approx(0.5 * 2.0 / 10.0)
    # only the along-axis part of the error counts: a lateral offset does nothing
    lateral, _ = agent.predict(obs(tip=(18.0, 5.0), target=(20.0, 9.0)))
    assert lateral[0] == pytest.approx(action[0])


def test_action_is_clamped_and_reverses_past_the_target():
    agent = PDAgent(PDGains(kp=5.0, kd=0.0, limit=10.0))
    assert agent.predict(obs(tip=(0.0, 5.0)))[0][0] == 1.0
    assert agent.predict(obs(tip=(21.0, 5.0)))[0][0] < 0


def test_derivative_acts_on_measured_speed_not_on_target_jumps():
    agent = PDAgent(PDGains(kp=1.0, kd=0.5, limit=100.0))
    still = agent.predict(obs(tip=(15.0, 5.0)))[0][0]
    moving = agent.predict(obs(tip=(15.0, 5.0), v=(4.0, 0.0)))[0][0]
    assert moving == pytest.approx(still - 0.5 * 4.0 / 100.0)


def test_axis_follows_the_estimated_angle_for_right_side_entries():
    agent = PDAgent(PDGains(kp=1.0, kd=0.0, limit=100.0))
    a = agent.predict(obs(tip=(20.0, 5.0), target=(10.0, 5.0), angle=180.0))[0][0]
    assert a == pytest.approx(10.0 / 100.0, abs=1e-6)


def test_retraction_drives_depth_to_zero():
    agent = PDAgent(PDGains(kp=1.0, kd=0.0, limit=10.0))
    a = agent.predict(obs(depth=4.0, retract=1))[0][0]
    assert a == pytest.approx(-0.4)


def test_batches_and_dict_observations():
    agent = PDAgent(PDGains())
    batch = np.stack([obs(tip=(18.0, 5.0)), obs(tip=(22.0, 5.0))])
    actions, _ = agent.predict(batch)
    assert actions.shape == (2, 1) and actions[0, 0] > 0 > actions[1, 0]
    single, _ = agent.predict({"state": batch[0], "image": np.zeros((4, 4, 1), np.uint8)})
    assert single[0] == actions[0, 0]


def test_image_only_observation_is_a_clear_error():
    with pytest.raises(ValueError, match="state observation"):
        PDAgent(PDGains()).predict(np.zeros((48, 64, 1), np.uint8))


def test_gains_come_from_config_per_mode(tmp_path):
    cfg = load_pd_config()
    assert PDAgent.from_config("force").gains == cfg.force
    path = tmp_path / "pd.yaml"
    path.write_text("velocity:\n  kp: -1\n")
    with pytest.raises(ValueError, match="velocity.kp"):
        load_pd_config(path)
    with pytest.raises(ValueError, match="control_mode"):
        PDAgent.from_config("torque")


def _einsum_command(gains: PDGains, obs: np.ndarray) -> np.ndarray:
    """The command as first written (axis_direction and einsum): the reference, bit for bit."""
    from needle_gym.geometry import axis_direction

    axis = axis_direction(obs[:, IDX["angle_deg"]])
    tip = obs[:, [IDX["tip_x_mm"], IDX["tip_y_mm"]]]
    target = obs[:, [IDX["target_x_mm"], IDX["target_y_mm"]]]
    velocity = obs[:, [IDX["tip_vx_mm_s"], IDX["tip_vy_mm_s"]]]
    error = np.einsum("ij,ij->i", target - tip, axis)
    rate = np.einsum("ij,ij->i", velocity, axis)
    retracting = obs[:, IDX["retracting"]] > 0.5
    error = np.where(retracting, -obs[:, IDX["depth_mm"]], error)
    rate = np.where(retracting, obs[:, IDX["speed_mm_s"]], rate)
    return gains.kp * error - gains.kd * rate


def test_command_matches_the_einsum_form_bit_for_bit():
    rng = np.random.default_rng(3)
    obs = rng.normal(0.0, 20.0, (4000, len(OBS_NAMES)))
    obs[::3] = np.where(rng.uniform(size=obs[::3].shape) < 0.5, 0.0, -0.0)  # signed zeros
    obs[1::7, IDX["angle_deg"]] = rng.choice([0.0, 90.0, 180.0, 270.0], len(obs[1::7]))
    gains = PDGains(kp=1.5, kd=0.3)
    got, want = PDAgent(gains).command(obs), _einsum_command(gains, obs)
    assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))


def test_one_observation_is_a_batch_row_bit_for_bit():
    rng = np.random.default_rng(4)
    obs = rng.normal(0.0, 40.0, (3000, len(OBS_NAMES))).astype(np.float32)
    obs[::5] = np.where(rng.uniform(size=obs[::5].shape) < 0.5, 0.0, -0.0)  # signed zeros
    obs[:, IDX["retracting"]] = rng.uniform(size=len(obs)) < 0.3
    obs[::11, IDX["tip_x_mm"]] = np.nan
    agent = PDAgent(PDGains(kp=2.0, kd=0.4, limit=10.0))
    batch, _ = agent.predict(obs)
    for row, want in zip(obs, batch, strict=True):
        got, _ = agent.predict(row)
        assert got.dtype == np.float32 and got.shape == (1,)
        assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(want))


def test_a_subclass_with_its_own_law_acts_by_it_on_one_observation():
    # encoder_only believes the tip lies at the encoder's depth along the planned axis; PD
    # believes the image: where the two disagree, so must their actions, one observation or many

    gains = PDGains(kp=0.5, kd=0.0, limit=10.0)
    o = obs(tip=(18.0, 5.0), target=(20.0, 5.0), depth=4.0)
    o[IDX["planned_angle_deg"]] = 0.0
    o[[IDX["planned_entry_x_mm"], IDX["planned_entry_y_mm"]]] = (10.0, 5.0)
    pd_action, _ = PDAgent(gains).predict(o)
    encoder_only = EncoderOnlyAgent(gains)
    action, _ = encoder_only.predict(o)
    assert pd_action[0] == pytest.approx(0.5 * 2.0 / 10.0)  # the image's tip: 2 mm short
    assert action.shape == (1,) and action[0] == pytest.approx(0.5 * 6.0 / 10.0)  # 10 - 4 mm
    assert np.array_equal(encoder_only.predict(o[None])[0][0], action)
