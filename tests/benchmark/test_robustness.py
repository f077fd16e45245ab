"""Robustness sweeps: the axes file, level overrides, breaking points, the sweep end to end,
false detections and the tracker modes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from needle_gym.benchmark.jobs import EpisodeRecord
from needle_gym.benchmark.robustness import (
    MIN_LEVELS,
    NEVER,
    Axis,
    Cell,
    Level,
    SweepResult,
    breaking_point,
    load_axes,
    localizer_overrides,
    summarize_cell,
    sweep_jobs,
)
from needle_gym.cli import run_command
from needle_gym.config import TrackerConfig
from needle_gym.envs.sensing import FALSE_DETECTION
from needle_gym.localization.tracking import KalmanTracker

# the axes issue 15 asks for, by the shipped file's names
REQUIRED_AXES = {"speckle", "gain", "needle_echo", "insertion_angle", "out_of_plane",
                 "slice_thickness", "reverberation", "shadow", "tissue_motion", "dropped_frames",
                 "latency", "false_detections"}  # fmt: skip


def test_the_shipped_axes_file_is_valid_and_covers_every_axis():
    scenario, axes = load_axes()  # every level's overrides build a config (checked inside)
    assert scenario == "default"
    assert REQUIRED_AXES <= set(axes)
    for axis in axes.values():
        assert len(axis.levels) >= MIN_LEVELS and axis.summary and axis.unit
        assert len(set(axis.values)) == len(axis.values)  # distinct levels
        # mild to failure: the values run one way
        steps = np.sign(np.diff(axis.values))
        assert np.all(steps == steps[0]), axis.name


def test_a_level_s_overrides_reach_the_env_s_config():
    _, axes = load_axes()
    echo = axes["needle_echo"]
    cells = [Cell("needle_echo", 3, "faithful", "raw"), Cell("latency", 4, "oracle")]
    jobs = sweep_jobs("default", axes, cells, episodes=1)
    env = gym.make("NeedleInsert-v0", scenario=jobs[0].scenario, **jobs[0].env_overrides)
    cfg = env.unwrapped.base_config
    assert cfg.ultrasound.needle_echo_db == echo.levels[3].value != 30.0
    assert cfg.localizer.name == "faithful" and cfg.tracker.mode == "raw"
    assert cfg.env.randomize_medium  # the scenario's own overrides stay under the axis's
    env = gym.make("NeedleInsert-v0", scenario=jobs[1].scenario, **jobs[1].env_overrides)
    cfg = env.unwrapped.base_config
    assert cfg.env.latency_frames == axes["latency"].levels[4].value == 8
    assert cfg.env.sensing == "oracle" and cfg.tracker.mode == "gated"


def test_an_axis_s_common_overrides_go_under_its_levels():
    _, axes = load_axes()
    angle = axes["insertion_angle"]
    over = angle.level_overrides(2)
    assert over["env"]["target_depth_range_mm"] == [15.0, 25.0]
    assert over["env"]["insertion_angle_range_deg"] == [angle.values[2]] * 2


def _axes_file(tmp_path: Path, axes: dict) -> Path:
    path = tmp_path / "axes.yaml"
    path.write_text(yaml.safe_dump({"scenario": "default", "axes": axes}))
    return path


LEVELS = [{"value": v, "overrides": {"env": {"latency_frames": int(v)}}} for v in range(1, 6)]


@pytest.mark.parametrize(("axis", "message"), [
    ({"levels": LEVELS[:4]}, "4 levels; at least 5"),
    ({"levels": LEVELS, "colour": "red"}, "unknown key 'colour'"),
    ({"levels": [*LEVELS[:4], {"value": 9, "overrides": {"env": {"latency_frame": 9}}}]},
     "axis 'lag' level 9"),
    ({"levels": [*LEVELS[:4], {"value": 9, "overrides": {"env": {"latency_frames": -1}}}]},
     "latency_frames"),
])  # fmt: skip
def test_a_bad_axes_file_names_the_axis_and_the_problem(tmp_path, axis, message):
    with pytest.raises(ValueError, match=message):
        load_axes(_axes_file(tmp_path, {"lag": axis}))


def test_localizers_by_name():
    assert localizer_overrides("hough") == {"localizer": {"name": "hough"}}
    assert localizer_overrides("tests.toy_localizers:X") == {
        "localizer": {"name": "tests.toy_localizers:X"}
    }
    with pytest.raises(ValueError, match="expected one of"):
        localizer_overrides("sobel")


# ----------------------------------------------------------------------------- breaking points


@pytest.mark.parametrize(("rates", "expected"), [
    ([1.0, 0.9, 0.7, 0.9, 0.5], 3),  # the first level below 0.8, not the last
    ([1.0, 0.8, 0.8, 0.85, 0.8], NEVER),  # 0.8 holds
    ([0.5, 1.0, 1.0, 1.0, 1.0], 1),  # broken at the mild end already
    ([1.0, None, 0.79, 1.0, 1.0], 3),  # a level without episodes is skipped
    ([None] * 5, NEVER),
])  # fmt: skip
def test_breaking_point_known_answers(rates, expected):
    assert breaking_point([1, 2, 3, 4, 5], rates) == expected


def _records(wins: int, n: int) -> list[EpisodeRecord]:
    return [EpisodeRecord("default@v1", "pd", i, i, success=i < wins,
                          final_error_mm=0.5 if i < wins else 3.0, tracking_rmse_mm=0.2,
                          detection_rate=0.9, gate_rejections=i) for i in range(n)]  # fmt: skip


def _result(successes: dict[str, list[int]], imaging: bool = True) -> SweepResult:
    axis = Axis("echo", "", "dB", tuple(Level(v) for v in (30, 20, 10, 5, 0)), imaging)
    cells = [Cell("echo", i, loc) for loc in successes for i in range(5)]
    records = [_records(w, 10) for loc in successes for w in successes[loc]]
    r = SweepResult("default", {"echo": axis}, list(successes), ["gated"], 10, 0, "serial",
                    "pd", cells, records, 1.0)  # fmt: skip
    r.figures = [summarize_cell(rs) for rs in records]
    return r


def test_breaking_points_per_axis_and_localizer_and_the_oracle_sanity_check():
    r = _result({"oracle": [10, 10, 10, 10, 9], "fast": [10, 9, 7, 2, 0]})
    assert r.breaking_points == {"echo": {"oracle": NEVER, "fast": 10}}
    assert r.sanity() == []
    table = r.table()["echo"]
    assert table["levels"] == [30, 20, 10, 5, 0]
    assert table["fast"]["success_rate"] == [1.0, 0.9, 0.7, 0.2, 0.0]
    lo, hi = table["fast"]["success_ci95"][2]
    assert lo < 0.7 < hi  # Wilson
    assert table["fast"]["gate_rejections_mean"][0] == 4.5
    assert table["fast"]["final_error_mm_median"][4] == 3.0
    broken = _result({"oracle": [10, 5, 10, 10, 10], "fast": [10, 10, 10, 2, 0]})
    assert broken.sanity() == ["echo: oracle breaks at 20, before fast (5)"]
    assert _result({"oracle": [10, 5, 10, 10, 10], "fast": [10] * 5}, imaging=False).sanity() == []


# ----------------------------------------------------------------------------- end to end


def test_a_tiny_sweep_writes_every_file_and_the_json_keys(tmp_path, capsys):
    short = {"env": {"time_limit_s": 0.6}}
    echo = [
        {"value": v, "overrides": {"ultrasound": {"needle_echo_db": v}}} for v in (30, 20, 10, 5, 0)
    ]
    axes = {
        "latency": {"summary": "lag", "unit": "frames", "levels": LEVELS, "overrides": short},
        "needle_echo": {"summary": "echo", "unit": "dB", "imaging": True, "overrides": short,
                        "levels": echo},
    }  # fmt: skip
    path = _axes_file(tmp_path, axes)
    code = run_command("robustness", ["--axes-file", str(path), "--levels", "0,4",
                                      "--localizers", "oracle,fast", "--trackers", "gated,raw",
                                      "--episodes", "1", "--backend", "serial", "--out",
                                      str(tmp_path / "runs"), "--json"])  # fmt: skip
    assert code == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    run_dir = Path(out["run_dir"])
    for name in ("results.json", "cells.csv", "records.csv", "report.md", "success_vs_level.png",
                 "final_error_vs_level.png"):  # fmt: skip
        assert (run_dir / name).stat().st_size > 0, name
    assert not list(run_dir.glob(".*tmp*"))
    assert out["axes"]["latency"]["levels"] == [1.0, 5.0]
    assert out["axes"]["needle_echo"]["levels"] == [30.0, 0.0]
    for axis in ("latency", "needle_echo"):
        for series in ("oracle", "fast", "oracle/raw", "fast/raw"):
            figures = out["axes"][axis][series]
            assert len(figures["success_rate"]) == len(figures["success_ci95"]) == 2
            assert len(figures["final_error_mm_median"]) == 2
            assert out["breaking_points"][axis][series] in (NEVER, *out["axes"][axis]["levels"])
    # 0.6 s: nobody reaches the target; the sweep says so, with its intervals
    assert out["axes"]["latency"]["fast"]["success_rate"] == [0.0, 0.0]
    assert out["breaking_points"]["latency"]["fast"] == 1.0
    assert out["episodes_run"] == 16 and out["cells"] == 16 and not out["errors"]
    rows = list(csv.DictReader((run_dir / "cells.csv").open()))
    assert len(rows) == 16 and {r["tracker"] for r in rows} == {"gated", "raw"}
    assert json.loads((run_dir / "results.json").read_text())["records_digest"] == \
        out["records_digest"]  # fmt: skip
    assert "| latency | frames |" in (run_dir / "report.md").read_text()


def _stopped_sweep_args(tmp_path: Path) -> list[str]:
    short = {"env": {"time_limit_s": 0.4}}
    lag = {"summary": "lag", "unit": "frames", "levels": LEVELS, "overrides": short}
    # the same episodes: each runs once (one marked as an imaging axis, for the page)
    axes = {"latency": lag, "lag_again": {**lag, "imaging": True}}
    return ["--axes-file", str(_axes_file(tmp_path, axes)), "--levels", "0,2,4", "--localizers",
            "oracle", "--episodes", "2", "--backend", "serial", "--no-plots", "--out",
            str(tmp_path / "runs"), "--json"]  # fmt: skip


def test_a_stopped_sweep_resumes_from_its_journal_with_the_same_records(tmp_path, capsys):
    assert run_command("robustness", _stopped_sweep_args(tmp_path)) == 0
    whole = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    run_dir = Path(whole["run_dir"])
    journal = (run_dir / "journal.jsonl").read_text().splitlines()
    assert whole["episodes_run"] == 12 and len(journal) == whole["episodes_distinct"] == 6
    assert whole["episodes_resumed"] == 0
    assert whole["axes"]["lag_again"]["oracle"] == whole["axes"]["latency"]["oracle"]
    # a stop after two episodes, the third line cut short by the kill
    (run_dir / "journal.jsonl").write_text("\n".join(journal[:2]) + "\n" + journal[2][:40])
    (run_dir / "results.json").unlink()
    # --resume alone: the options come back from command.json (the 0.4 s limit, 3 levels)
    assert run_command("robustness", ["--resume", str(run_dir), "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert resumed["run_dir"] == str(run_dir) and resumed["episodes_resumed"] == 2
    assert resumed["records_digest"] == whole["records_digest"]
    assert resumed["axes"]["latency"]["levels"] == [1.0, 3.0, 5.0]
    assert json.loads((run_dir / "results.json").read_text())["episodes_run"] == 12
    # resuming a finished sweep runs nothing; a page it publishes carries the stamp the run
    # folder took when the sweep started, naming the sweep's options and the page
    page = tmp_path / "docs" / "learned_localizer.md"
    started = json.loads((run_dir / "stamp.json").read_text())
    started["date"] = "2000-01-01 00:00 UTC"  # told apart from a stamp taken at the resume
    (run_dir / "stamp.json").write_text(json.dumps(started))
    assert run_command("robustness", ["--resume", str(run_dir), "--json", "--markdown",
                                      str(page)]) == 0  # fmt: skip
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["episodes_resumed"] == 6 and again["records_digest"] == whole["records_digest"]
    stamped = json.loads((page.parent / "data" / "robustness.json").read_text())["stamp"]
    assert stamped["command"].startswith("needle-gym robustness --preset quick --axes all "
                                         "--levels 0,2,4 --localizers oracle")  # fmt: skip
    assert stamped["command"].endswith(f"--markdown {page}")
    assert stamped["date"] == "2000-01-01 00:00 UTC"
    # a sweep from before run folders kept a stamp: the page says which resume finished it
    (run_dir / "stamp.json").unlink()
    assert run_command("robustness", ["--resume", str(run_dir), "--markdown", str(page)]) == 0
    stamped = json.loads((page.parent / "data" / "robustness.json").read_text())["stamp"]
    assert stamped["command"].endswith(f"--markdown {page} (finished by --resume {run_dir})")
    assert stamped["date"] != "2000-01-01 00:00 UTC"
    assert not (run_dir / "stamp.json").exists()


def test_a_sweep_without_imaging_axes_refuses_the_localizer_page_before_any_work(tmp_path,
                                                                              capsys):  # fmt: skip
    lag = {"summary": "lag", "unit": "frames", "levels": LEVELS, "overrides": {}}
    page = tmp_path / "docs" / "learned_localizer.md"
    with pytest.raises(SystemExit):
        run_command("robustness", ["--axes-file", str(_axes_file(tmp_path, {"latency": lag})),
                                   "--out", str(tmp_path / "runs"), "--markdown", str(page)])
    assert "this sweep has none" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() and not page.exists()


def test_resume_needs_a_sweep_s_run_folder(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command("robustness", ["--resume", str(tmp_path)])
    assert exit_.value.code == 2
    assert "no command.json" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "message"), [
    (["--axes", "wobble"], "unknown axis 'wobble'"),
    (["--localizers", "sobel"], "expected one of"),
    (["--trackers", "median"], "tracker 'median'"),
    (["--levels", "0,9"], "index 9 outside"),
    (["--episodes", "0"], "--episodes must be at least 1"),
])  # fmt: skip
def test_bad_arguments_exit_2_before_any_work(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_:
        run_command("robustness", [*args, "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# ----------------------------------------------------------------------------- false detections


def _reasons(env_kw: dict, steps: int = 300) -> tuple[list[str], list[float]]:
    """Localizer reasons and false detections' distances from the true tip, needle at rest."""
    env = gym.make("NeedleInsert-v0", env={"sensing": "oracle", "time_limit_s": 100.0, **env_kw})
    _, info = env.reset(seed=11)
    reasons, distances = [], []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        loc = info["localizer"]
        reasons.append(loc["reason"])
        if loc["reason"] == FALSE_DETECTION:
            offset = loc["tip_mm"] - (info["true_tip_mm"] - info["probe_offset_mm"])
            distances.append(float(np.linalg.norm(offset)))
        assert not (terminated or truncated)
    return reasons, distances


def test_false_detections_come_at_their_rate_and_distance_on_their_own_stream():
    reasons, distances = _reasons({"false_detection_prob": 0.3, "frame_drop_prob": 0.2})
    arrived = [r for r in reasons if r != "frame lost"]
    rate = sum(r == FALSE_DETECTION for r in arrived) / len(arrived)
    assert 0.2 < rate < 0.4  # 0.3 +- 4 standard errors of ~240 frames
    assert distances and min(distances) >= 2.0 - 1e-9 and max(distances) <= 10.0 + 1e-9
    # the same frames are lost with and without the false detections: their own stream
    plain, _ = _reasons({"frame_drop_prob": 0.2})
    assert [r == "frame lost" for r in plain] == [r == "frame lost" for r in reasons]
    assert FALSE_DETECTION not in plain


# ----------------------------------------------------------------------------- tracker modes


def test_the_raw_tracker_passes_detections_through_and_holds_between_them():
    tr = KalmanTracker(TrackerConfig(mode="raw"), dt_s=0.05)
    tr.reset(initial_mm=np.array([0.0, 0.0]))
    zs = [np.array([1.0, 2.0]), np.array([40.0, -30.0]), np.array([1.1, 2.1])]  # an outlier too
    for z in zs:
        est = tr.step(z, velocity_input_mm_s=np.array([5.0, 0.0]))
        np.testing.assert_array_equal(est.position_mm, z)
        assert est.updated and not est.gated
    held = tr.step(None, velocity_input_mm_s=np.array([5.0, 0.0]))
    np.testing.assert_array_equal(held.position_mm, zs[-1])
    np.testing.assert_array_equal(held.velocity_mm_s, [0.0, 0.0])
    assert tr.rejected_count == 0


@pytest.mark.parametrize(("mode", "gated"), [("gated", True), ("kalman", False)])
def test_the_gate_rejects_an_outlier_only_in_gated_mode(mode, gated):
    tr = KalmanTracker(TrackerConfig(mode=mode), dt_s=0.05)
    tr.reset(initial_mm=np.array([0.0, 0.0]))
    for _ in range(10):
        tr.step(np.array([0.0, 0.0]))
    est = tr.step(np.array([20.0, 0.0]))
    assert est.gated is gated and est.updated is not gated
    assert (est.position_mm[0] > 1.0) is not gated  # the filter moved toward it


def test_the_raw_tracker_in_the_env_observes_the_localizer_s_tip():
    env = gym.make("NeedleInsert-v0", env={"sensing": "oracle", "oracle_noise_mm": 0.5},
                   tracker={"mode": "raw"})  # fmt: skip
    env.reset(seed=2)
    for _ in range(20):
        _, _, _, _, info = env.step(np.full(1, 0.5, np.float32))
        assert info["detected"] and not info["tip_gated"]
        np.testing.assert_allclose(info["kalman_tip_mm"], info["localizer"]["tip_mm"])
