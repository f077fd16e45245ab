"""The paper's tracking study (issue 17): protocol, noise model, optimizer, report, command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from needle_gym.cli import run_command
from needle_gym.config import TrackerConfig
from needle_gym.paper import kalman_study as ps
from needle_gym.paper.protocol import (
    PAPER_FRAMES_PER_RUN,
    PHASE_FRAMES,
    TipNoise,
    detection_by_visible_length,
    noisy_measurements,
    record_paper_run,
    with_measurements,
)
from needle_gym.paper.replay import replay_batch
from needle_gym.paper.tracking_grid import RecordedRun, replay, rms
from needle_gym.paper.tuning import minimize_log, surface
from needle_gym.seeds import split_seed

PAPER_KEYS = {"frames", "runs", "run_rmse_min_mm", "run_rmse_max_mm", "rmse_mm", "best_q",
              "best_r", "optimum_inside_range"}  # fmt: skip
IMAGE_KEYS = {"raw_localizer_rmse_mm_all_frames", "raw_localizer_rmse_mm_detected"}
START = np.array([3.0, 5.0])
AXIS = np.array([0.8, 0.6])


def track(n: int, speed_mm_s: float = 8.0, turn: int | None = None, dt: float = 0.05):
    """Truth and encoder velocity of a tip leaving START along AXIS, back after ``turn``."""
    k = np.arange(1, n + 1)
    depth = speed_mm_s * dt * np.where(k <= (turn or n), k, 2 * (turn or n) - k)
    speed = np.where(k <= (turn or n), speed_mm_s, -speed_mm_s)
    return START + depth[:, None] * AXIS, speed[:, None] * AXIS


def synthetic_run(
    rng: np.random.Generator, n: int = 60, noise_mm: float = 1.0, turn: int | None = None,
    misaligned: slice | None = None,
) -> RecordedRun:  # fmt: skip
    truth, u = track(n, turn=turn)
    mis = np.zeros(n, bool)
    if misaligned is not None:
        mis[misaligned] = True
    measured = truth + rng.normal(0, noise_mm / np.sqrt(2), truth.shape)
    shown = np.linalg.norm(truth - START, axis=1)  # the shaft from the entry to the tip
    return RecordedRun(measured, truth, mis, u, success=True, dt_s=0.05, start_mm=START,
                       visible_length_mm=shown)  # fmt: skip


def test_the_optimizer_finds_a_known_optimum_inside_the_range():
    res = minimize_log(lambda q, r: (np.log10(q) - 1) ** 2 + (np.log10(r) + 0.5) ** 2 + 1,
                       ((-1, 3), (-2, 1)))  # fmt: skip
    assert res.q == pytest.approx(10.0, rel=0.02) and res.r == pytest.approx(10**-0.5, rel=0.02)
    assert res.inside and res.widenings == 0 and res.value == pytest.approx(1.0, abs=1e-4)


def test_an_optimum_outside_the_range_widens_it_until_inside():
    res = minimize_log(lambda q, r: (np.log10(q) - 4.5) ** 2 + np.log10(r) ** 2, ((-1, 2), (-1, 1)))
    assert res.inside and res.widenings == 2 and res.bounds_log10[0] == (-1, 6)
    assert res.q == pytest.approx(10**4.5, rel=0.02)


def test_an_unbounded_objective_is_reported_on_the_edge():
    res = minimize_log(lambda q, r: -np.log10(q) + np.log10(r) ** 2, ((-1, 1), (-1, 1)),
                       max_widenings=1)  # fmt: skip
    assert not res.inside and res.q == pytest.approx(1e3, rel=0.01)
    with pytest.raises(ValueError, match="low < high"):
        minimize_log(lambda q, r: q, ((1, 1), (0, 1)))


def test_surface_is_a_log_grid_centred_on_the_optimum():
    s = surface(lambda q, r: q * r, (10.0, 0.5), half_decades=1.0, n=5)
    assert s["q"][2] == pytest.approx(10.0) and s["r"][0] == pytest.approx(0.05)
    assert np.array(s["value"]).shape == (5, 5) and s["value"][4][4] == pytest.approx(500.0)


@pytest.mark.parametrize("velocity_input", [False, True])
def test_batched_replay_equals_the_tracker_frame_by_frame(velocity_input):
    rng = np.random.default_rng(3)
    runs = [synthetic_run(rng, 50, turn=25), synthetic_run(rng, 40, noise_mm=0.3)]
    runs[0].measured[10:14] = np.nan  # a gap
    runs[1].measured[20:27] += 6.0  # outliers: gated, then the track restarts on them
    cfg = TrackerConfig(process_accel_mm_s2=5.0, measurement_std_mm=0.4, max_rejections_n=4,
                        robot_velocity_input=velocity_input)  # fmt: skip
    for one, batched in zip([replay(r, cfg) for r in runs], replay_batch(runs, cfg), strict=True):
        assert one.shape == batched.shape and np.allclose(one, batched, atol=1e-9)


def test_the_filter_beats_raw_noise_on_a_constant_velocity_track():
    run = synthetic_run(np.random.default_rng(0), 200, noise_mm=1.0)
    cfg = TrackerConfig(process_accel_mm_s2=1.0, measurement_std_mm=1.0, robot_velocity_input=False)
    raw = rms(np.linalg.norm(run.measured - run.truth, axis=1))
    assert rms(replay_batch([run], cfg)[0]) < 0.5 * raw


def test_tuned_filter_beats_raw_noise_on_held_out_insert_retract_tracks():
    rng = np.random.default_rng(0)
    runs = [synthetic_run(rng, 80, noise_mm=1.0, turn=40) for _ in range(6)]
    study = ps.paper_study(runs, TrackerConfig(), "oracle", TipNoise(1.0, "none"), seed=1,
                           progress=False)  # fmt: skip
    s = study.summary
    assert s["optimum_inside_range"] and s["frames"] == 480 and s["runs"] == 6
    assert s["raw_measurement_rmse_mm_detected"] == pytest.approx(1.0, rel=0.1)
    assert s["rmse_mm"] < 0.6 * s["raw_measurement_rmse_mm_detected"]  # held-out runs
    assert len(s["models"]["constant_velocity"]["folds"]) == 2


def test_the_noise_model_is_gaussian_of_the_stated_rms_and_seeded():
    run = synthetic_run(np.random.default_rng(0), 2000, misaligned=slice(100, 150))
    a = noisy_measurements(run, TipNoise(1.17, "none"), np.random.default_rng(5))
    assert rms(np.linalg.norm(a - run.truth, axis=1)) == pytest.approx(1.17, rel=0.05)
    b = noisy_measurements(run, TipNoise(1.17, "none"), np.random.default_rng(5))
    assert np.array_equal(a, b)
    dropped = noisy_measurements(run, TipNoise(), np.random.default_rng(5))
    assert np.array_equal(np.isnan(dropped[:, 0]), run.misaligned)


def test_a_misalignment_jump_measures_a_point_on_the_shaft():
    run = synthetic_run(np.random.default_rng(0), 200, misaligned=slice(100, 150))
    z = noisy_measurements(run, TipNoise(0.0, "jump"), np.random.default_rng(1))
    rel = (z[100:150] - START) @ AXIS / ((run.truth[100:150] - START) @ AXIS)
    assert np.allclose(rel, rel[0]) and 0.3 <= rel[0] <= 0.9  # one crossing per event
    assert np.allclose(z[:100], run.truth[:100])
    with pytest.raises(ValueError, match="misalignment"):
        TipNoise(misalignment="sideways")
    with pytest.raises(ValueError, match="rms_mm"):
        TipNoise(rms_mm=-1.0)
    with pytest.raises(ValueError, match="shape"):
        with_measurements(run, z[:5])


def test_held_measurements_start_at_the_entry_and_hold_the_last():
    run = synthetic_run(np.random.default_rng(0), 6)
    run.measured[[0, 1, 3]] = np.nan
    held = ps.held_measurements(run)
    assert np.array_equal(held[0], START) and np.array_equal(held[1], START)
    assert np.array_equal(held[3], run.measured[2]) and np.array_equal(held[5], run.measured[5])


def test_measurement_report_finds_a_lag_and_a_bias():
    truth, u = track(120, turn=60)
    measured = np.vstack([truth[:2] * 0 + START, truth[:-2]]) + 0.5 * AXIS  # 2 frames late
    run = RecordedRun(measured, truth, np.zeros(120, bool), u, success=True, dt_s=0.05,
                      start_mm=START)  # fmt: skip
    rep = ps.measurement_report([run])
    assert rep["lag_frames"] == 2 and rep["detected_fraction"] == 1.0
    aligned = with_measurements(run, truth + 0.5 * AXIS)
    assert ps.measurement_report([aligned])["bias_along_axis_mm"] == pytest.approx(0.5)


def test_a_paper_run_is_111_frames_in_then_111_out():
    run = record_paper_run("gelatin", seed=0, sensing="oracle")
    assert run.frames == PAPER_FRAMES_PER_RUN == 222 and run.success
    depth = np.linalg.norm(run.truth - run.start_mm, axis=1)
    assert depth[PHASE_FRAMES - 1] > 8.0  # at the target when it turns back
    assert np.argmax(depth) < PHASE_FRAMES + 3 and depth[-1] < 0.5  # then back at the entry


def fake_recorder(medium, runs, seed, sensing, progress, localizer="gabor",  # noqa: ARG001
                  localizer_settings=None):  # noqa: ARG001
    rng = np.random.default_rng(seed)
    recorded = [synthetic_run(rng, 60, noise_mm=0.5, turn=30) for _ in range(runs)]
    for r in recorded:
        r.measured[:4] = np.nan  # the image localizer misses the first millimetres
    return recorded


def test_detection_is_counted_by_the_length_of_shaft_the_frame_shows():
    n = 2 * PHASE_FRAMES
    length = np.r_[np.linspace(0.0, 30.0, PHASE_FRAMES), np.linspace(30.0, 0.0, PHASE_FRAMES)]
    measured = np.zeros((n, 2))
    measured[(length < 5.0) & (np.arange(n) >= PHASE_FRAMES)] = np.nan  # short, on the way out
    measured[length >= 20.0] = [0.3, 0.4]  # 0.5 mm off
    first_long = int(np.argmax(length >= 20.0))
    measured[first_long] = [3.0, 4.0]  # 5 mm off: another line than this needle
    run = RecordedRun(measured, np.zeros((n, 2)), np.zeros(n, bool), np.zeros((n, 2)), True,
                      0.05, visible_length_mm=length)  # fmt: skip
    det = detection_by_visible_length([run, run])
    by_band = {tuple(b["band_mm"]): b for b in det["bands"]}
    assert by_band[(20.0, None)]["tip_error_median_mm"] == pytest.approx(0.5)
    assert by_band[(20.0, None)]["off_by_2mm"] == 2 and by_band[(10.0, 20.0)]["off_by_2mm"] == 0
    assert by_band[(10.0, 20.0)]["tip_error_median_mm"] == 0.0
    short = by_band[(2.0, 5.0)]
    assert short["frames"] == 2 * int(((length >= 2) & (length < 5)).sum())
    assert short["insertion"]["detection_rate"] == 1.0
    assert short["retraction"]["detection_rate"] == 0.0
    assert by_band[(20.0, None)]["detection_rate"] == 1.0
    assert sum(b["frames"] for b in det["bands"]) == 2 * n
    shown = length >= 2.0
    missed = (length < 5.0) & (np.arange(n) >= PHASE_FRAMES) & shown
    assert det["at_least_2mm"]["detection_rate"] == pytest.approx(1 - missed.sum() / shown.sum())
    unrecorded = RecordedRun(measured, measured, np.zeros(n, bool), measured, True, 0.05)
    with pytest.raises(ValueError, match="without visible_length_mm"):
        detection_by_visible_length([unrecorded])


@pytest.mark.parametrize("sensing", ["oracle", "image"])
def test_the_command_prints_the_paper_keys_and_writes_its_files(sensing, tmp_path, capsys,
                                                                monkeypatch):  # fmt: skip
    monkeypatch.setattr(ps, "record_paper_runs", fake_recorder)
    argv = ["--runs", "6", "--sensing", sensing, "--out", str(tmp_path), "--json"]
    assert run_command("tracking-study", argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert PAPER_KEYS <= set(s) and (IMAGE_KEYS <= set(s)) == (sensing == "image")
    assert s["frames"] == 360 and s["runs"] == 6 and s["optimum_inside_range"] is True
    run_dir = Path(s["run_dir"])
    for name in ("rms_surface.png", "tip_error.png"):
        assert (run_dir / name).stat().st_size > 0, name
    tuned = yaml.safe_load((run_dir / "tracker_tuned.yaml").read_text())
    cv = tuned["constant_velocity"]["tracker"]
    assert cv["process_accel_mm_s2"] == s["best_q"] and cv["robot_velocity_input"] is False
    assert ("encoder_velocity" in tuned) == (sensing == "image")
    assert json.loads((run_dir / "study.json").read_text())["rmse_mm"] == s["rmse_mm"]
    assert ("detection_by_visible_length" in s) == (sensing == "image")
    if sensing == "image":  # the first 4 frames (under 2 mm of shaft) missed, the rest found
        assert s["detection_by_visible_length"]["at_least_2mm"]["detection_rate"] == 1.0
        assert s["detection_by_visible_length"]["bands"][0]["detection_rate"] < 1.0
    assert (s["split"], s["first_seed"]) == ("train", 0)


def test_the_study_runs_on_train_or_tune_and_refuses_test(tmp_path, capsys, monkeypatch):
    seen = []
    monkeypatch.setattr(ps, "record_paper_runs",
                        lambda medium, runs, seed, *a, **k: seen.append(seed)
                        or fake_recorder(medium, runs, seed, "oracle", False))  # fmt: skip
    argv = ["--runs", "2", "--out", str(tmp_path), "--split", "tune", "--seed", "1"]
    assert run_command("tracking-study", argv) == 0
    assert seen == [split_seed("tune", 1, 0)]
    with pytest.raises(SystemExit):
        run_command("tracking-study", [*argv[:4], "--split", "test"])
    assert "test split is for the reported benchmark only" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("sensing", ["oracle", "image"])
def test_the_command_on_two_real_paper_runs(sensing, tmp_path, capsys):
    argv = ["--runs", "2", "--sensing", sensing, "--out", str(tmp_path), "--json"]
    assert run_command("tracking-study", argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["frames"] == 444 and s["frames_per_run"] == [222] and s["optimum_inside_range"]
    raw = s["raw_measurement_rmse_mm_all_frames"]
    if sensing == "oracle":  # every frame measured, with noise: the tuned filter smooths it
        assert s["measurement"]["detected_fraction"] == 1.0
        assert s["rmse_mm"] < raw
    else:
        # the localizer loses the needle on much of the retraction: the encoder-driven model
        # bridges the gaps far better than holding the last detection, and than the paper's
        # constant-velocity model, which coasts through them
        assert s["raw_localizer_rmse_mm_all_frames"] == raw
        assert s["measurement"]["detected_fraction"] < 1.0
        encoder = s["models"]["encoder_velocity"]["rmse_mm"]
        assert encoder < raw and encoder < s["rmse_mm"]


def test_localizer_settings_reach_the_study_and_bad_ones_are_refused(tmp_path, capsys,
                                                                     monkeypatch):  # fmt: skip
    seen = []

    def recorder(*args):
        seen.append(args[-1])
        return fake_recorder(*args)

    monkeypatch.setattr(ps, "record_paper_runs", recorder)
    argv = ["--runs", "2", "--sensing", "image", "--out", str(tmp_path), "--json",
            "--localizer-set", "entry_min_length_mm=2"]  # fmt: skip
    assert run_command("tracking-study", argv) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert seen == [{"entry_min_length_mm": 2}]
    assert s["localizer_settings"] == {"entry_min_length_mm": 2}
    for bad, words in (("bogus=1", "unknown key bogus"), ("entry_min_length_mm=-1", "out of range"),
                       ("novalue", "expected KEY=VALUE")):  # fmt: skip
        with pytest.raises(SystemExit):
            run_command("tracking-study", [*argv[:-1], bad])
        assert words in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run_command("tracking-study", ["--localizer-set", "entry_min_length_mm=2"])
    assert "--sensing image" in capsys.readouterr().err
