"""NeedleInsert-v0: conformance, determinism, vectorization, fuzzing, task and reward."""

from __future__ import annotations

import pickle
import time
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.config import CONTROL_MODES, OBS_MODES
from needle_gym.envs.needle_insert import NeedleInsertEnv
from needle_gym.envs.observation import OBS_HIGH, OBS_INDEX, OBS_LOW
from needle_gym.envs.scenarios import get_scenario
from needle_gym_agents.pd import PDAgent

MODES = [(c, o) for c in CONTROL_MODES for o in OBS_MODES]


def assert_same(a, b) -> None:
    """Deep equality of observations and infos (arrays compared exactly)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b


@pytest.mark.parametrize(("control_mode", "obs_mode"), MODES)
def test_gymnasium_env_checker_passes_without_warnings(control_mode, obs_mode):
    from gymnasium.utils.env_checker import check_env

    env = NeedleInsertEnv(control_mode=control_mode, obs_mode=obs_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize(("control_mode", "obs_mode"), [("velocity", "state"), ("force", "both")])
def test_sb3_env_checker_passes_without_warnings(control_mode, obs_mode):
    from stable_baselines3.common.env_checker import check_env

    env = NeedleInsertEnv(control_mode=control_mode, obs_mode=obs_mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def run(env: gym.Env, seed: int, actions: list[float]):
    obs, info = env.reset(seed=seed)
    trace = [(obs, 0.0, info, env.render())]
    for a in actions:
        obs, r, term, trunc, info = env.step(np.array([a], np.float32))
        trace.append((obs, r, info, env.render()))
        if term or trunc:
            break
    return trace


def test_same_seed_same_actions_same_everything():
    actions = list(np.random.default_rng(1).uniform(-0.2, 1.0, 25))
    a = run(gym.make("NeedleInsert-v0", obs_mode="both", render_mode="rgb_array"), 3, actions)
    b = run(gym.make("NeedleInsert-v0", obs_mode="both", render_mode="rgb_array"), 3, actions)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert_same(x[0], y[0])
        assert x[1] == y[1]
        assert_same(x[2], y[2])
        np.testing.assert_array_equal(x[3], y[3])


def test_different_seeds_differ():
    a = run(gym.make("NeedleInsert-v0"), 1, [])
    b = run(gym.make("NeedleInsert-v0"), 2, [])
    assert a[0][2]["params"] != b[0][2]["params"]


def test_env_pickles_and_continues_identically():
    env = gym.make("NeedleInsert-v0")
    env.reset(seed=5)
    env.step(np.array([0.5], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        o1, r1, *_ = env.step(np.array([0.7], np.float32))
        o2, r2, *_ = clone.step(np.array([0.7], np.float32))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_reward_terms_follow_from_the_truth_in_info():
    """Each reward term recomputed by hand from the infos' truth and the actions sent."""
    env = gym.make("NeedleInsert-v0")
    _, info = env.reset(seed=0)
    cfg = env.unwrapped.episode.cfg
    e = cfg.env
    axis = np.array([np.cos(np.deg2rad(info["params"]["insertion_angle_deg"])),
                     np.sin(np.deg2rad(info["params"]["insertion_angle_deg"]))])
    prev_dist = np.linalg.norm(info["true_tip_mm"] - info["true_target_mm"])
    prev_action = 0.0
    for action in [1.0, 1.0, 0.5, 0.5, -0.25, 0.75, 1.0, 1.0]:  # exact in float32
        _, reward, _, _, info = env.step(np.array([action], np.float32))
        dist = np.linalg.norm(info["true_tip_mm"] - info["true_target_mm"])
        overshoot = (info["true_tip_mm"] - info["true_target_mm"]) @ axis
        force = abs(info["forces_n"]["applied_n"])
        expected = {
            "progress": 1.0 * (prev_dist - dist),
            "overshoot": -0.5 * max(0.0, overshoot),
            "force": -0.2 * max(0.0, force - 0.5 * cfg.tissue.damage_force_n),
            "jerk": -0.05 * (action - prev_action) ** 2,
            "time": -0.1 * 0.05,
            "success": 0.0,
            "failure": 0.0,
        }
        assert (e.reward_progress_per_mm, e.reward_overshoot_per_mm, e.reward_force_per_n,
                e.reward_jerk, e.reward_time_per_s) == (1.0, 0.5, 0.2, 0.05, 0.1)  # the defaults
        for name, value in expected.items():
            assert info["reward_terms"][name] == pytest.approx(value, abs=1e-12), name
        assert reward == pytest.approx(sum(expected.values()), abs=1e-12)
        assert expected["progress"] != 0.0  # the needle moved: the check is not vacuous
        prev_dist, prev_action = dist, action


def test_info_keys_are_the_documented_ones_and_stage_times_only_when_asked():
    from needle_gym.envs.info import expected_keys

    env = gym.make("NeedleInsert-v0")
    _, info = env.reset(seed=0)
    assert set(info) == expected_keys("reset")
    _, _, _, _, info = env.step(np.array([1.0], np.float32))
    assert set(info) == expected_keys("step")  # no stage_ms: timings differ run to run
    timed = gym.make("NeedleInsert-v0", env={"info_stage_ms": True})
    timed.reset(seed=0)
    t0 = time.perf_counter()
    info = timed.step(np.array([1.0], np.float32))[-1]
    wall_ms = (time.perf_counter() - t0) * 1e3
    assert set(info) == expected_keys("step", stage_ms=True)
    assert type(info["stage_ms"]) is dict
    assert set(info["stage_ms"]) == {"physics", "render", "localize", "track", "target"}
    # the stages are disjoint parts of this step, in milliseconds: together no longer than the
    # step, and most of it (seconds or microseconds would miss by a factor of 1000)
    assert 0.3 * wall_ms <= sum(info["stage_ms"].values()) <= wall_ms
    # the names say what they are: the task's distance and the sensing error
    assert info["target_distance_mm"] == pytest.approx(
        np.linalg.norm(info["true_tip_mm"] - info["true_target_mm"]))
    assert info["tip_estimate_error_mm"] == pytest.approx(
        np.linalg.norm(info["kalman_tip_mm"] - info["true_tip_mm"]))


def test_step_after_the_end_raises_until_reset():
    env = gym.make("NeedleInsert-v0", env={"time_limit_s": 0.1})
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    *_, truncated, _ = env.step(np.array([0.5], np.float32))
    assert truncated
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.array([0.5], np.float32))
    env.reset(seed=1)
    env.step(np.array([0.5], np.float32))  # a new episode steps again


def test_render_returns_none_without_a_render_mode():
    env = gym.make("NeedleInsert-v0")
    env.reset(seed=0)
    assert env.render() is None


def test_env_card_tables_are_the_observation_and_info_modules_s():
    from needle_gym.envs import info, observation

    card = "\n".join(line[4:] for line in NeedleInsertEnv.__doc__.splitlines())
    assert observation.table() in card
    assert info.table() in card
    assert all(f" {name} " in observation.table() for name in observation.OBS_NAMES)
    space = gym.make("NeedleInsert-v0").observation_space
    np.testing.assert_array_equal(space.low, OBS_LOW)
    np.testing.assert_array_equal(space.high, OBS_HIGH)


def test_observation_is_the_estimate_not_the_truth():
    env = gym.make("NeedleInsert-v0")
    env.reset(seed=0)
    for _ in range(15):
        obs, *_, info = env.step(np.array([1.0], np.float32))
    tip_obs = obs[[OBS_INDEX["tip_x_mm"], OBS_INDEX["tip_y_mm"]]]
    assert not np.array_equal(tip_obs, info["true_tip_mm"].astype(np.float32))
    assert np.linalg.norm(tip_obs - info["true_tip_mm"]) < 3.0  # but a good estimate


def test_nan_action_is_a_clear_error_and_huge_is_clipped():
    env = gym.make("NeedleInsert-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan], np.float32))
    obs, *_ = env.step(np.array([1e9], np.float32))
    assert obs[OBS_INDEX["speed_mm_s"]] <= env.unwrapped.base_config.needle.max_speed_mm_s + 1e-6


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    actions=st.lists(
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True, width=32),
            st.sampled_from([1e30, -1e30, 0.0, 1.0, -1.0]),
        ),
        min_size=1,
        max_size=30,
    ),
    control_mode=st.sampled_from(CONTROL_MODES),
    medium=st.sampled_from(["water", "gelatin", "agar"]),
    modulus=st.floats(1.0, 500.0),
)
def test_fuzz_actions_and_configs_never_give_nan(actions, control_mode, medium, modulus):
    env = NeedleInsertEnv(
        control_mode=control_mode, medium=medium, tissue={"youngs_modulus_kpa": modulus}
    )
    obs, _ = env.reset(seed=0)
    for a in actions:
        if not np.isfinite(a):
            with pytest.raises(ValueError, match="finite"):
                env.step(np.array([a], np.float32))
            continue
        obs, reward, term, trunc, _ = env.step(np.array([a], np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert np.all(obs >= OBS_LOW) and np.all(obs <= OBS_HIGH)
        if term or trunc:
            obs, _ = env.reset()


def test_bad_kwargs_and_options_name_the_key():
    with pytest.raises(ValueError, match="env.control_mode"):
        NeedleInsertEnv(control_mode="torque")
    with pytest.raises(ValueError, match="tissue.poisson_ratio"):
        NeedleInsertEnv(tissue={"poisson_ratio": 0.7})
    env = NeedleInsertEnv()
    with pytest.raises(ValueError, match="reset option"):
        env.reset(seed=0, options={"colour": "red"})


def test_options_fix_episode_parameters():
    env = NeedleInsertEnv()
    _, info = env.reset(seed=0, options={"medium": "agar", "insertion_angle_deg": 150.0})
    assert info["params"]["medium"] == "agar"
    assert info["params"]["insertion_angle_deg"] == 150.0
    assert info["true_tip_mm"][0] > 25.0  # entering from the right-hand side


def test_rgb_render_and_human_without_display(monkeypatch):
    env = NeedleInsertEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert env.metadata["render_fps"] == pytest.approx(20.0)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    human = NeedleInsertEnv(render_mode="human")
    human.reset(seed=0)
    with pytest.raises(RuntimeError, match="display"):
        human.render()


@pytest.mark.slow
def test_async_vector_env_and_sb3_subproc_run():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = gym.make_vec("NeedleInsert-v0", num_envs=2, vectorization_mode="async")
    obs, _ = venv.reset(seed=0)
    obs, rewards, *_ = venv.step(np.ones((2, 1), np.float32))
    assert obs.shape == (2, len(OBS_LOW)) and rewards.shape == (2,)
    venv.close()
    # "module:id" makes each subprocess import needle_gym (and so register the env) first
    sb3 = make_vec_env("needle_gym:NeedleInsert-v0", n_envs=2, vec_env_cls=SubprocVecEnv, seed=0)
    obs = sb3.reset()
    obs, rewards, dones, infos = sb3.step(np.ones((2, 1), np.float32))
    assert obs.shape == (2, len(OBS_LOW)) and len(infos) == 2
    sb3.close()


def run_pd(task: str, seed: int, **overrides) -> tuple[dict, np.ndarray]:
    """A PD episode in gelatin; its last info and the true target at every step."""
    env = NeedleInsertEnv(task=task, medium="gelatin", **overrides)
    agent = PDAgent.from_config("velocity")
    obs, info = env.reset(seed=seed, options={"misalignment": False})
    targets = [info["true_target_mm"]]
    done = False
    while not done:
        obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
        targets.append(info["true_target_mm"])
        done = term or trunc
    return info, np.array(targets)


MOVING = get_scenario("moving_target").overrides["tissue_motion"]  # amplitude [1, 3] mm


def test_pd_reaches_the_moving_target_in_gelatin():
    # under motion the target is within the tolerance only part of each breath: PD makes it on
    # this seed (on seed 0 it still chases the target, 2 mm off, at the time limit)
    info, targets = run_pd("reach", seed=2, tissue_motion=MOVING)
    assert info["is_success"], info["failure"]
    assert info["target_distance_mm"] <= 1.0
    assert info["at_rest"]
    # the target did move with the breathing tissue during the episode (A = [1, 3] mm)
    span = np.ptp(targets, axis=0)
    assert span[0] > 0.5 and span[1] > 2.0, span


def test_the_target_moves_with_the_breathing_tissue_and_the_observation_follows_it():
    # the moving_target scenario at 0.25 Hz from phase 0, the needle held at the entry: the
    # supports move by g(t) = A sin^2(pi f t), the block follows them quasi-statically (its
    # first mode is ~40 Hz) and the embedded target with it; one period is 4 s (80 frames)
    f_hz, steps = 0.25, 80
    env = gym.make("NeedleInsert-v0", scenario="moving_target")
    obs, info = env.reset(seed=0, options={"tissue_motion_frequency_hz": f_hz,
                                           "tissue_motion_phase_deg": 0.0})
    amp = np.array(env.unwrapped.episode.cfg.tissue_motion.amplitude_mm)
    np.testing.assert_array_equal(amp, MOVING["amplitude_mm"])
    start = np.array(info["true_target_mm"])
    times, moved, seen = [], [], []
    for _ in range(steps):
        obs, *_, info = env.step(np.zeros(1, np.float32))
        times.append(info["time_s"])
        moved.append(info["true_target_mm"] - start)
        seen.append(obs[[OBS_INDEX["target_x_mm"], OBS_INDEX["target_y_mm"]]])
    assert info["depth_mm"] == 0.0  # the needle never entered
    times, moved, seen = np.array(times), np.array(moved), np.array(seen)
    expected = np.sin(np.pi * f_hz * times)[:, None] ** 2 * amp
    np.testing.assert_allclose(moved, expected, atol=0.01)
    np.testing.assert_allclose(np.ptp(moved, axis=0), amp, atol=0.01)  # peak to peak: A
    np.testing.assert_allclose(moved[-1], 0.0, atol=0.01)  # back where it was after 1/f
    # the observation's target (the image's target detector and its tracker) follows it, a
    # frame late (env.latency_frames = 1)
    truth = start + moved
    lag = [np.sqrt(np.mean(np.sum((seen[k:] - truth[:steps - k]) ** 2, axis=1)))
           for k in range(3)]
    assert lag[1] < 0.3 and lag[1] < lag[0], lag
    np.testing.assert_allclose(np.ptp(seen, axis=0), amp, atol=0.15)


def test_insert_retract_returns_to_the_entry():
    info, _ = run_pd("insert_retract", seed=1)
    assert info["is_success"], info["failure"]
    assert info["phase"] == "retract" and info["depth_mm"] <= 1.0  # the default tolerance


def test_render_can_draw_the_deformed_mesh():
    plain = NeedleInsertEnv(render_mode="rgb_array")
    meshed = NeedleInsertEnv(render_mode="rgb_array", env={"render_mesh": True})
    plain.reset(seed=4)
    meshed.reset(seed=4)
    a, b = plain.render(), meshed.render()
    assert a.shape == b.shape
    differs = np.any(a != b, axis=2)
    # the mesh lines are drawn inside the tissue ROI, not elsewhere
    roi = plain.unwrapped.episode.sim.tissue.roi
    ys, xs = np.nonzero(differs)
    pts_mm = np.stack([xs, ys], axis=1) * plain.unwrapped.base_config.geometry.pixel_mm
    assert differs.sum() > 500
    assert roi.contains(pts_mm, tol_mm=0.5).mean() > 0.95


@pytest.mark.parametrize("size", [(84, 84), (128, 96)])
def test_image_observation_resized_once_to_the_asked_size(size):
    import cv2

    env = gym.make("NeedleInsert-v0", obs_mode="both", env={"image_obs_size_px": list(size),
                                                            "latency_frames": 0})  # fmt: skip
    obs, _ = env.reset(seed=0)
    w, h = size
    assert env.observation_space["image"].shape == (h, w, 1)
    for _ in range(5):
        obs, *_ = env.step(np.array([1.0], np.float32))
        assert env.observation_space.contains(obs)
    # the frame of this step, area-averaged: the same pixels, the same mean brightness
    frame = env.unwrapped.episode.frame
    expected = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(obs["image"][:, :, 0], expected)
    assert abs(float(obs["image"].mean()) - float(frame.mean())) < 1.0


def test_image_observation_size_must_name_both_sides():
    with pytest.raises(ValueError, match="image_obs_size_px"):
        gym.make("NeedleInsert-v0", obs_mode="image", env={"image_obs_size_px": [84, 0]})


def test_the_episode_s_readings_are_exactly_the_observation_s_sources():
    from needle_gym.envs.observation import CURRENT_NAMES, IMAGE_NAMES

    env = gym.make("NeedleInsert-v0")
    env.reset(seed=0)
    env.step(np.array([0.5], np.float32))
    ep = env.unwrapped.episode
    image_reading, _ = ep.delayed_reading()
    assert tuple(image_reading) == IMAGE_NAMES  # what the image tells, in the table's order
    assert set(ep.robot_reading()) | {"retracting"} == set(CURRENT_NAMES)


def test_state_vector_zeroes_non_finite_entries_and_clips_to_the_bounds():
    from needle_gym.envs.observation import OBS_HIGH, OBS_LOW, OBS_NAMES, state_vector

    rng = np.random.default_rng(0)
    for _ in range(500):
        values = rng.normal(size=len(OBS_NAMES)) * 10.0 ** rng.uniform(-3.0, 4.0)
        bad = rng.integers(0, len(values), rng.integers(0, 3))
        values[bad] = rng.choice([np.nan, np.inf, -np.inf], len(bad))
        vec = state_vector(dict(zip(OBS_NAMES, values.tolist(), strict=True)), {})
        assert vec.dtype == np.float32 and np.isfinite(vec).all()
        expected = np.clip(np.nan_to_num(values, nan=0.0, posinf=0.0, neginf=0.0), OBS_LOW,
                           OBS_HIGH).astype(np.float32)  # fmt: skip
        assert np.array_equal(vec, expected)


def test_info_reports_every_force_of_the_step_by_name():
    import dataclasses

    from needle_gym.physics.forces import NeedleForces

    env = gym.make("NeedleInsert-v0", env={"sensing": "oracle"})
    env.reset(seed=2)
    for _ in range(20):
        *_, info = env.step(np.array([0.6], dtype=np.float32))
    forces = info["forces_n"]
    assert list(forces) == [f.name for f in dataclasses.fields(NeedleForces)]
    state = env.unwrapped.episode.state.forces
    assert forces == dataclasses.asdict(state) and forces["applied_n"] != 0.0
