"""sensing=surrogate: the fitted error model, its sensor, the fit's round trip, the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.envs.surrogate import SurrogateSensor, SurrogateState, load_surrogate
from needle_gym.evaluation.surrogate_fit import LENGTH_BINS_MM, fit_model
from needle_gym.evaluation.surrogate_plots import stationary_detection

NBINS = len(LENGTH_BINS_MM)


def cell(p_hit=0.9, p_miss=0.2, bias=(0.1, -0.05), scale=(0.2, 0.1), df=6.0, rho=0.7,
         outlier_rate=0.0, outliers=()):  # fmt: skip
    return {"p_detect_after_hit": [p_hit] * NBINS, "p_detect_after_miss": [p_miss] * NBINS,
            "along": {"bias": bias[0], "scale_lo": scale[0], "scale_hi": scale[0], "df": df},
            "across": {"bias": bias[1], "scale_lo": scale[1], "scale_hi": scale[1], "df": df},
            "rho": rho,
            "outlier_rate": outlier_rate, "outliers": [list(o) for o in outliers]}  # fmt: skip


def model(**kw) -> dict:
    hidden = {**cell(), "p_detect_after_hit": 0.3, "p_detect_after_miss": 0.02}
    medium = {"in_plane": cell(**kw), "crossing": cell(**kw), "hidden": hidden,
              "angle": {"bias": 0.5, "std": 0.2},
              "target": {"p_detect": 0.8, "bias_mm": [0.0, 0.1], "std_mm": [0.2, 0.2]}}
    return {"length_bins_mm": list(LENGTH_BINS_MM), "media": {"pooled": medium}}


STATE = SurrogateState(np.array([20.0, 12.0]), np.array([20.0, 12.0]), np.array([1.0, 0.0]),
                       15.0, True, 0.0)  # fmt: skip


def draws(m: dict, n: int, state: SurrogateState = STATE, seed: int = 0):
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(seed))  # falls back to pooled
    return [sensor.tip(state) for _ in range(n)]


def test_detection_is_the_two_state_chain():
    results = draws(model(p_hit=0.9, p_miss=0.2), 20_000)
    hit = np.array([r.detected for r in results])
    assert hit.mean() == pytest.approx(stationary_detection(0.9, 0.2), abs=0.02)
    after_hit = hit[1:][hit[:-1]]
    assert after_hit.mean() == pytest.approx(0.9, abs=0.02)


def test_errors_have_the_bias_spread_and_correlation_of_the_model():
    results = draws(model(p_hit=1.0, p_miss=1.0, df=8.0, rho=0.6), 20_000)
    e = np.array([r.tip_mm - STATE.visible_tip_mm for r in results])  # direction +x: (along, n)
    assert e.mean(axis=0) == pytest.approx([0.1, -0.05], abs=0.02)
    t_std = np.sqrt(8.0 / 6.0)  # a Student-t of 8 dof
    assert e.std(axis=0) == pytest.approx([0.2 * t_std, 0.1 * t_std], rel=0.08)
    lag1 = np.corrcoef(e[:-1, 0], e[1:, 0])[0, 1]
    assert lag1 == pytest.approx(0.6, abs=0.05)
    angles = np.array([r.angle_deg for r in results])
    assert angles.mean() == pytest.approx(0.5, abs=0.02)


def test_outliers_come_at_their_rate_from_the_recorded_ones():
    results = draws(model(p_hit=1.0, p_miss=1.0, outlier_rate=0.1, outliers=[(8.0, 4.0)]), 5000)
    far = np.array([np.allclose(r.tip_mm - STATE.visible_tip_mm, [8.0, 4.0]) for r in results])
    assert far.mean() == pytest.approx(0.1, abs=0.015)


def test_a_hidden_needle_is_found_only_by_false_detections_at_their_rate():
    hidden = SurrogateState(None, np.array([20.0, 12.0]), np.array([1.0, 0.0]), 0.0, False, 0.0)
    hit = np.array([r.detected for r in draws(model(), 20_000, hidden)])
    assert hit.mean() == pytest.approx(stationary_detection(0.3, 0.02), abs=0.01)


def test_the_target_is_detected_at_its_rate_with_its_noise():
    sensor = SurrogateSensor(model(), "agar", np.random.default_rng(1))
    got = [sensor.target(np.array([10.0, 20.0])) for _ in range(5000)]
    found = np.array([g for g in got if g is not None])
    assert len(found) / len(got) == pytest.approx(0.8, abs=0.02)
    assert found.mean(axis=0) == pytest.approx([10.0, 20.1], abs=0.02)


def synthetic_rows(m: dict, episodes: int = 60, frames: int = 150) -> list[dict]:
    rows = []
    for ep in range(episodes):
        sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(100 + ep))
        for f in range(frames):
            r = sensor.tip(STATE)
            e = (r.tip_mm - STATE.visible_tip_mm) if r.detected else (np.nan, np.nan)
            rows.append({"episode": ep, "frame": f, "medium": "gelatin", "kind": "in_plane",
                         "length_mm": 15.0, "detected": r.detected, "along_mm": e[0],
                         "across_mm": e[1], "angle_error_deg": r.angle_deg if r.detected
                         else np.nan, "target_detected": False, "target_dx_mm": np.nan,
                         "target_dy_mm": np.nan})  # fmt: skip
    return rows


def test_the_fit_recovers_a_known_model():
    truth = model(p_hit=0.85, p_miss=0.3, bias=(0.15, -0.1), scale=(0.25, 0.12), df=5.0,
                  rho=0.5)  # fmt: skip
    fitted = fit_model(synthetic_rows(truth))["media"]["gelatin"]["in_plane"]
    b = int(np.searchsorted(LENGTH_BINS_MM, 15.0, side="right") - 1)
    assert fitted["p_detect_after_hit"][b] == pytest.approx(0.85, abs=0.03)
    assert fitted["p_detect_after_miss"][b] == pytest.approx(0.3, abs=0.05)
    assert fitted["along"]["bias"] == pytest.approx(0.15, abs=0.02)
    for side in ("scale_lo", "scale_hi"):
        assert fitted["across"][side] == pytest.approx(0.12, rel=0.15)
        assert fitted["along"][side] == pytest.approx(0.25, rel=0.15)
    assert fitted["rho"] == pytest.approx(0.5, abs=0.08)
    assert 3.0 < fitted["along"]["df"] < 9.0


def test_a_skewed_error_gets_a_scale_per_side():
    truth = model(p_hit=1.0, p_miss=1.0, rho=0.0)
    truth["media"]["pooled"]["in_plane"]["along"].update(scale_lo=0.1, scale_hi=0.4)
    fitted = fit_model(synthetic_rows(truth))["media"]["gelatin"]["in_plane"]["along"]
    assert fitted["scale_lo"] == pytest.approx(0.1, rel=0.15)
    assert fitted["scale_hi"] == pytest.approx(0.4, rel=0.15)


def test_a_missing_model_says_how_to_make_one():
    with pytest.raises(FileNotFoundError, match="fit-surrogate"):
        load_surrogate("no_such_model")


def test_the_env_runs_on_the_shipped_model_without_a_frame():
    env = gym.make("NeedleInsert-v0", medium="gelatin", env={"sensing": "surrogate"})
    obs, _ = env.reset(seed=0)
    detected = []
    for _ in range(60):
        obs, _, term, trunc, info = env.step(np.array([0.5], np.float32))
        assert env.observation_space.contains(obs)
        detected.append(info["detected"])
        if term or trunc:
            break
    assert env.unwrapped.episode.frame is None
    assert 0.3 < np.mean(detected) <= 1.0 and info["tip_estimate_error_mm"] < 3.0
    env.close()


def test_a_frame_that_did_not_change_keeps_its_error():
    """A stalled needle in still tissue shows the same frame: the localizer's error persists
    (rho_static), while a moving needle's error decorrelates at rho."""
    m = model(p_hit=1.0, p_miss=1.0, rho=0.0)
    m["media"]["pooled"]["in_plane"]["rho_static"] = 0.999
    still = np.array([r.tip_mm for r in draws(m, 400)])  # STATE never moves
    assert np.abs(np.diff(still[1:, 0])).max() < 0.05
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(0))
    moving = []
    for k in range(400):
        st = SurrogateState(STATE.visible_tip_mm + [0.1 * k, 0.0], STATE.true_tip_mm + [0.1 * k, 0],
                            STATE.direction, 15.0, True, 0.0)  # fmt: skip
        moving.append(sensor.tip(st).tip_mm[0] - 0.1 * k)
    assert abs(np.corrcoef(moving[:-1], moving[1:])[0, 1]) < 0.15
