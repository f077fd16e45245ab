"""Scenarios: the shipped registry, user files, and what gym.make does with them."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.config import MEDIA, config_dir, load_config
from needle_gym.envs.scenarios import Scenario, get_scenario, scenario_dir, scenario_names

REQUIRED = ("default", "force", "moving_target", "misaligned", "latency", "dropout", "stiff",
            "steep", "insert_retract", "hard", "pushed_target")  # fmt: skip


def test_the_registry_holds_the_required_scenarios_each_explained():
    assert set(REQUIRED) <= set(scenario_names())
    assert {p.stem for p in scenario_dir().glob("*.yaml")} - {"index"} == set(scenario_names())
    for name in scenario_names():
        s = get_scenario(name)
        assert s.name == name and s.version >= 1 and s.episodes >= 100


def _said(summary: str, pattern: str) -> list[float]:
    """The numbers a summary states (``pattern``'s groups); it must state them."""
    found = re.search(pattern, " ".join(summary.split()))
    assert found, f"the summary no longer says {pattern!r}: {summary}"
    return [float(g) for g in found.groups()]


@pytest.mark.parametrize("name", scenario_names())
def test_each_summary_states_what_its_overrides_set(name):
    # what a summary says makes the scenario hard, checked against the config it builds: a
    # changed override with a stale summary (or a new scenario without a claim here) fails
    s = get_scenario(name)
    cfg, plain = load_config(**s.overrides), load_config()
    env, text = cfg.env, s.summary
    if name == "default":
        lo, hi = _said(text, r"off by about ([\d.]+)-([\d.]+) mm")
        # a Gaussian error of std s is off by 0.8 s on average (see CalibrationConfig)
        for std in (cfg.calibration.lateral_std_mm, cfg.calibration.axial_std_mm):
            assert lo <= 0.8 * std <= hi
        assert "five media" in text and env.randomize_medium and len(MEDIA) == 5
        assert "nothing moves" in text and not cfg.tissue_motion.moves
        assert cfg.probe_motion.drift_std_mm_s == 0.0 and not any(
            cfg.probe_motion.breathing_amplitude_mm)
    elif name == "force":
        assert text.startswith("Force control") and env.control_mode == "force"
    elif name == "moving_target":
        assert _said(text, r"\(([\d.]+)-([\d.]+) Hz\)") == list(
            cfg.tissue_motion.frequency_range_hz)
        amp = np.abs(cfg.tissue_motion.amplitude_mm)
        assert "a few millimetres" in text and 1.0 <= amp.max() <= 5.0
    elif name == "misaligned":
        oop, usual = cfg.out_of_plane, plain.out_of_plane
        assert text.startswith("Frequent, long out-of-plane events")
        assert oop.event_rate_per_s >= 5 * usual.event_rate_per_s  # frequent
        assert oop.duration_range_s[0] >= usual.duration_range_s[1]  # long
        assert oop.tilt_range_deg[0] > 0.0  # tilted through the plane
    elif name == "latency":
        lo, hi, lo_ms, hi_ms = _said(text, r"(\d+)-(\d+) frames \((\d+)-(\d+) ms\)")
        assert [lo, hi] == [env.latency_frames, env.latency_frames + env.latency_spread_frames]
        assert [lo_ms, hi_ms] == pytest.approx([lo * cfg.dt_s * 1e3, hi * cfg.dt_s * 1e3])
    elif name == "dropout":
        assert text.startswith("Lost frames") and env.frame_drop_prob > 0.0
        assert "localizer misses" in text and env.localizer_miss_prob > 0.0
    elif name == "stiff":
        assert _said(text, r"a ([\d.]+) N puncture") == [cfg.needle.puncture_force_n]
        assert _said(text, r"cuts against ([\d.]+) N") == [cfg.needle.cutting_force_n]
        assert "under force control" in text and env.control_mode == "force"
        assert cfg.tissue.youngs_modulus_kpa > load_config(medium=cfg.medium).tissue \
            .youngs_modulus_kpa  # stiffer than its medium's preset
    elif name == "steep":
        assert _said(text, r"\((\d+)-(\d+) deg\)") == list(env.insertion_angle_range_deg)
        assert env.insertion_angle_range_deg[0] >= plain.env.insertion_angle_range_deg[1]
    elif name == "insert_retract":
        assert "insertion then retraction" in text and env.task == "insert_retract"
    elif name == "hard":
        assert text.startswith("Moving target, misalignment, latency and dropout at once")
        parts = {n: load_config(**get_scenario(n).overrides)
                 for n in ("moving_target", "misaligned", "latency", "dropout")}
        assert cfg.tissue_motion == parts["moving_target"].tissue_motion
        assert cfg.out_of_plane == parts["misaligned"].out_of_plane
        assert env.latency_frames == parts["latency"].env.latency_frames
        assert env.frame_drop_prob == parts["dropout"].env.frame_drop_prob
    elif name == "pushed_target":
        preset = load_config(medium=cfg.medium)
        assert text.startswith("Soft tissue that the needle drags") and not env.randomize_medium
        assert cfg.tissue.youngs_modulus_kpa < preset.tissue.youngs_modulus_kpa  # soft
        assert cfg.needle.friction_n_per_mm > preset.needle.friction_n_per_mm  # drags
        assert cfg.needle.cutting_force_n > preset.needle.cutting_force_n
    else:
        pytest.fail(f"{name}: no claim of its summary is checked here")


@pytest.mark.parametrize("name", REQUIRED)
def test_every_shipped_scenario_makes_an_env_that_resets_and_steps(name):
    env = gym.make("NeedleInsert-v0", scenario=name)
    obs, info = env.reset(seed=1)
    obs, *_ = env.step(env.action_space.sample() * 0 + 0.5)
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    cfg = env.unwrapped.episode.cfg
    assert cfg.env.control_mode == get_scenario(name).control_mode
    env.close()


def test_scenarios_set_what_their_names_say():
    def cfg(name):
        env = gym.make("NeedleInsert-v0", scenario=name)
        env.reset(seed=0)
        return env.unwrapped.episode.cfg

    assert cfg("moving_target").tissue_motion.moves
    assert not cfg("default").tissue_motion.moves
    assert cfg("force").env.control_mode == "force"
    assert 2 <= cfg("latency").env.latency_frames <= 4
    assert cfg("dropout").env.frame_drop_prob > 0 and cfg("dropout").env.localizer_miss_prob > 0
    assert cfg("steep").geometry.insertion_angle_deg >= 45
    assert cfg("insert_retract").env.task == "insert_retract"
    assert cfg("stiff").medium == "agar" and cfg("stiff").env.control_mode == "force"
    hard = cfg("hard")
    assert hard.tissue_motion.moves and hard.env.frame_drop_prob > 0
    assert hard.out_of_plane.event_rate_per_s == cfg("misaligned").out_of_plane.event_rate_per_s


def test_keyword_overrides_go_over_the_scenario():
    env = gym.make("NeedleInsert-v0", scenario="latency", env={"latency_frames": 7,
                                                                "latency_spread_frames": 0})
    env.reset(seed=0)
    assert env.unwrapped.episode.cfg.env.latency_frames == 7
    assert env.unwrapped.episode.cfg.env.randomize_medium  # the rest of the scenario stays


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def test_a_user_file_can_build_on_shipped_scenarios(tmp_path):
    path = _write(tmp_path / "deep.yaml", "name: deep\nversion: 3\nepisodes: 150\n"
                  "summary: deep targets behind a moving lesion\nbase: [moving_target]\n"
                  "overrides:\n  env: {target_depth_range_mm: [26.0, 30.0]}\n")  # fmt: skip
    s = get_scenario(path)
    assert (s.label, s.episodes) == ("deep@v3", 150)
    assert s.overrides["tissue_motion"] == get_scenario("moving_target").overrides["tissue_motion"]
    env = gym.make("NeedleInsert-v0", scenario=path)
    _, info = env.reset(seed=0)
    assert 26.0 <= info["params"]["target_depth_mm"] <= 30.0


@pytest.mark.parametrize(("text", "message"), [
    ("name: x\nflavour: 1\n", "unknown key 'flavour'"),
    ("name: x\nversion: 0\n", "version=0"),
    ("name: x\noverrides:\n  tissue: {youngs_modulus_kpa: -3}\n", "youngs_modulus_kpa"),
    ("name: x\noverrides:\n  tisue: {youngs_modulus_kpa: 3}\n", "tisue"),
    ("name: x\nbase: [no_such_scenario]\n", "no_such_scenario"),
])  # fmt: skip
def test_bad_scenario_files_name_the_file_and_the_problem(tmp_path, text, message):
    path = _write(tmp_path / "bad.yaml", text)
    with pytest.raises(ValueError, match=message):
        get_scenario(path)


def test_a_cycle_of_bases_is_refused(tmp_path):
    _write(tmp_path / "a.yaml", f"name: a\nbase: [{tmp_path / 'b.yaml'}]\n")
    _write(tmp_path / "b.yaml", f"name: b\nbase: [{tmp_path / 'a.yaml'}]\n")
    with pytest.raises(ValueError, match="cycle"):
        get_scenario(str(tmp_path / "a.yaml"))


def test_unknown_names_and_missing_files_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="expected one of default"):
        gym.make("NeedleInsert-v0", scenario="moving_targte")
    with pytest.raises(FileNotFoundError, match="nothere.yaml"):
        get_scenario(str(tmp_path / "nothere.yaml"))


def test_a_scenario_object_passes_through():
    s = Scenario("mine", 1, "a test scenario", {"env": {"latency_frames": 3}})
    env = gym.make("NeedleInsert-v0", scenario=s)
    env.reset(seed=0)
    assert env.unwrapped.scenario is s and env.unwrapped.episode.cfg.env.latency_frames == 3


CANDIDATES = config_dir() / "scenario_candidates"


@pytest.mark.parametrize("path", sorted(CANDIDATES.glob("*.yaml")), ids=lambda p: p.stem)
def test_each_candidate_loads_under_its_own_name_outside_the_suite(path):
    s = get_scenario(str(path))
    assert s.name == path.stem and s.version >= 1 and len(s.summary) > 80
    assert s.name not in scenario_names()  # kept apart until screened and frozen


def test_the_candidates_set_their_mechanisms():
    layered = load_config(**get_scenario(str(CANDIDATES / "layered.yaml")).overrides)
    assert layered.env.control_mode == "force" and layered.needle.layers_n == 2
    lost = load_config(**get_scenario(str(CANDIDATES / "lost_needle.yaml")).overrides)
    # the needle leaves the slice entirely: the smallest offset is beyond its thickness
    assert lost.out_of_plane.offset_range_mm[0] > lost.ultrasound.slice_thickness_mm
