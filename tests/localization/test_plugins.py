"""Plug-in localizers: the registry, gym.make(localizer=...), the guard, the routing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.config import LOCALIZER_NAMES, LocalizerConfig, load_config
from needle_gym.envs.observation import OBS_INDEX
from needle_gym.localization.plugins import (
    GaborPlugin,
    GuardedLocalizer,
    LocalizerPrior,
    PluginLocalizer,
    check_result,
    detection,
    make_localizer,
)
from needle_gym.localization.types import LocalizationResult
from tests import toy_localizers as toys

FRAME = np.zeros((48, 64), np.uint8)
PRIOR = LocalizerPrior(planned_angle_deg=30.0, planned_entry_mm=np.array([4.0, 4.0]))


def run(steps: int = 4, **kwargs):
    """A few steps at a constant action; the observations and the last info."""
    env = gym.make("NeedleInsert-v0", **kwargs)
    obs, info = env.reset(seed=3)
    seen = [obs]
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(np.array([0.5], np.float32))
        seen.append(obs)
        if term or trunc:
            break
    return np.array(seen), info, env


def test_a_toy_localizer_from_the_tests_folder_runs_in_the_env_by_module_and_class():
    obs, info, _ = run(localizer="tests.toy_localizers:PredictedTip")
    assert np.isfinite(obs).all()
    assert info["localizer"]["detected"] and info["localizer"]["confidence"] == 0.5


def test_a_class_and_an_instance_plug_in_and_see_the_frame_and_the_prior():
    obs, info, _ = run(localizer=toys.PredictedTip)
    assert np.isfinite(obs).all() and info["localizer"]["detected"]
    toy = toys.PredictedTip()
    _, _, env = run(steps=3, localizer=toy)
    assert len(toy.calls) == 4  # the reset's frame and three steps
    shape, dtype, pixel_mm, prior = toy.calls[-1]
    ep = env.unwrapped.episode
    assert shape == (480, 640) and dtype == "uint8" and pixel_mm == pytest.approx(0.08)
    assert prior.planned_angle_deg == pytest.approx(ep.planned_angle_deg)
    np.testing.assert_allclose(prior.planned_entry_mm, ep.planned_entry_mm)
    assert prior.previous is not None and prior.previous.detected
    assert np.isfinite(prior.predicted_tip_mm).all() and prior.depth_mm > 0.0


def test_the_same_instance_serves_every_episode_of_an_env():
    toy = toys.PredictedTip()
    env = gym.make("NeedleInsert-v0", localizer=toy)
    env.reset(seed=0)
    env.reset(seed=1)
    assert len(toy.calls) == 2


def test_a_tip_in_mm_without_an_angle_is_completed():
    _, info, env = run(steps=2, localizer=toys.TipOnlyMm)
    assert info["localizer"]["detected"]
    ep = env.unwrapped.episode
    assert info["localizer"]["angle_deg"] == pytest.approx(ep.planned_angle_deg)
    np.testing.assert_allclose(ep.localization.tip_px, ep.localization.tip_mm / 0.08)


@pytest.mark.parametrize(("toy", "reason"), [
    (toys.Broken, "raised RuntimeError: toy failure"),
    (toys.NaNTip, "not 2 finite numbers"),
    (toys.WrongType, "returned dict, not a LocalizationResult"),
    (toys.Scribbler, "read-only"),
])  # fmt: skip
def test_a_plug_in_that_raises_or_returns_garbage_is_not_detected_with_a_reason(toy, reason):
    obs, info, _ = run(localizer=toy)
    assert np.isfinite(obs).all()
    assert not info["localizer"]["detected"] and reason in info["localizer"]["reason"]
    assert info["localizer"]["tip_mm"] is None
    assert obs[-1, OBS_INDEX["detected"]] == 0.0
    assert obs[-1, OBS_INDEX["frames_since_detection"]] > 0.0


def test_the_default_is_the_gabor_localizer_and_fast_names_it():
    default, _, _ = run()
    np.testing.assert_array_equal(default, run(localizer="gabor")[0])
    np.testing.assert_array_equal(default, run(localizer="fast")[0])
    np.testing.assert_array_equal(default, run(localizer={"name": "fast"})[0])
    # the Gabor localizer behind the protocol gives the same episode bit for bit
    np.testing.assert_array_equal(default, run(localizer=GaborPlugin())[0])


def test_faithful_by_name_is_the_faithful_mode():
    a, _, _ = run(steps=1, localizer="faithful")
    b, _, _ = run(steps=1, localizer={"mode": "faithful"})
    np.testing.assert_array_equal(a, b)


def test_hough_runs_in_the_env():
    obs, info, env = run(steps=4, localizer="hough")
    assert np.isfinite(obs).all()
    assert env.unwrapped.episode.plugin is not None
    assert isinstance(info["localizer"]["detected"], bool)


@pytest.mark.parametrize("name", ["oracle", "surrogate"])
def test_oracle_and_surrogate_select_the_sensing_mode(name):
    env = gym.make("NeedleInsert-v0", localizer=name)
    assert env.unwrapped.base_config.env.sensing == name
    assert env.unwrapped.base_config.localizer.name == name
    same = gym.make("NeedleInsert-v0", env={"sensing": name})
    a, _ = env.reset(seed=2)
    b, _ = same.reset(seed=2)
    np.testing.assert_array_equal(a, b)


def test_a_frame_localizer_without_frames_is_refused():
    with pytest.raises(ValueError, match="does not make"):
        gym.make("NeedleInsert-v0", localizer="hough", env={"sensing": "oracle"})
    with pytest.raises(ValueError, match="does not make"):
        gym.make("NeedleInsert-v0", localizer=toys.PredictedTip(), env={"sensing": "oracle"})
    with pytest.raises(ValueError, match="disagree"):
        gym.make("NeedleInsert-v0", localizer="oracle", env={"sensing": "surrogate"})


def test_a_bad_name_lists_the_choices():
    with pytest.raises(ValueError, match="localizer.name='nope'") as err:
        gym.make("NeedleInsert-v0", localizer="nope")
    for name in LOCALIZER_NAMES:
        assert name in str(err.value)
    assert "module:Class" in str(err.value)
    with pytest.raises(ValueError, match="localizer.name='houg'"):
        load_config(localizer={"name": "houg"})
    with pytest.raises(ValueError, match="expected one of"):
        make_localizer("nope")


@pytest.mark.parametrize(("spec", "match"), [
    ("no_such_module_xyz:Thing", "'no_such_module_xyz:Thing' could not be loaded: "
                                 "ModuleNotFoundError"),
    ("tests.toy_localizers:Missing", "'tests.toy_localizers:Missing' could not be loaded: "
                                     "AttributeError"),
    ("tests.toy_localizers:NoLocalize", "has no localize"),
    ("tests.toy_localizers:NeedsArguments", "building it with no arguments failed"),
])  # fmt: skip
def test_a_module_class_that_fails_to_load_names_it(spec, match):
    with pytest.raises(ValueError, match=match):
        gym.make("NeedleInsert-v0", localizer=spec)


def test_objects_without_localize_are_refused():
    with pytest.raises(ValueError, match="has no localize"):
        gym.make("NeedleInsert-v0", localizer=object())
    with pytest.raises(ValueError, match="localizer=None"):
        make_localizer(None)


def test_a_ready_instance_by_module_name():
    loc = make_localizer("tests.toy_localizers:INSTANCE")
    assert loc.plugin is toys.INSTANCE


def test_the_builtins_follow_the_protocol():
    for name in ("gabor", "fast", "faithful", "hough"):
        loc = make_localizer(name)
        assert isinstance(loc, GuardedLocalizer) and isinstance(loc.plugin, PluginLocalizer)
        res = loc.localize(FRAME, 0.08, PRIOR)
        assert not res.detected and res.reason
    assert make_localizer("oracle") is None and make_localizer("surrogate") is None


def test_check_result_keeps_a_sound_detection_and_completes_a_partial_one():
    good = LocalizationResult(True, np.array([10.0, 20.0]), np.array([0.8, 1.6]), 31.0, None,
                              None, None, 0.7, "", {})  # fmt: skip
    assert check_result(good, 0.08, PRIOR) is good
    partial = detection((10.0, 20.0), 0.08, None, confidence=3.0)
    fixed = check_result(partial, 0.08, PRIOR)
    assert fixed.angle_deg == 30.0 and fixed.confidence == 1.0
    no_angle = check_result(partial, 0.08, LocalizerPrior())
    assert not no_angle.detected and "angle_deg" in no_angle.reason
    bad_conf = detection((1.0, 2.0), 0.08, 30.0, confidence=float("nan"))
    assert "confidence" in check_result(bad_conf, 0.08, PRIOR).reason
    missed = LocalizationResult(False, np.array([np.nan, 0.0]), None, None, None, None, None,
                                0.0, "", {})  # fmt: skip
    out = check_result(missed, 0.08, PRIOR, "toy")
    assert not out.detected and out.tip_px is None and out.reason == "toy: not detected"


def test_the_localizer_config_keeps_the_name():
    assert LocalizerConfig().name == "gabor"
    assert load_config(localizer={"name": "tests.toy_localizers:Broken"}).localizer.name == (
        "tests.toy_localizers:Broken"
    )
    with pytest.raises(ValueError, match="localizer.name"):
        LocalizerConfig(name="a:")
