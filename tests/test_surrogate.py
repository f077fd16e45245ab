"""sensing=surrogate: the fitted error model, its sensor, the fit's round trip, the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.envs.surrogate import STILL_MM, SurrogateSensor, SurrogateState, load_surrogate
from needle_gym.evaluation.surrogate_fit import LENGTH_BINS_MM, add_motion, fit_model
from needle_gym.evaluation.surrogate_plots import stationary_detection

NBINS = len(LENGTH_BINS_MM)


def cell(p_hit=0.9, p_miss=0.2, bias=(0.1, -0.05), scale=(0.2, 0.1), df=6.0, rho=0.7,
         outlier_rate=0.0, outliers=(), still=None):  # fmt: skip
    return {"p_detect_after_hit": [p_hit] * NBINS, "p_detect_after_miss": [p_miss] * NBINS,
            "along": {"bias": bias[0], "scale_lo": scale[0], "scale_hi": scale[0], "df": df},
            "across": {"bias": bias[1], "scale_lo": scale[1], "scale_hi": scale[1], "df": df},
            "rho": rho, "still": still,
            "outlier_rate": outlier_rate, "outliers": [list(o) for o in outliers]}  # fmt: skip


def model(**kw) -> dict:
    hidden = {**cell(), "p_detect_after_hit": 0.3, "p_detect_after_miss": 0.02}
    medium = {"in_plane": cell(**kw), "crossing": cell(**kw), "hidden": hidden,
              "angle": {"bias": 0.5, "std": 0.2},
              "target": {"p_detect": 0.8, "bias_mm": [0.0, 0.1], "std_mm": [0.2, 0.2]}}
    return {"version": 2, "length_bins_mm": list(LENGTH_BINS_MM), "media": {"pooled": medium}}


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


def moved(k: int, step_mm: float) -> SurrogateState:
    """STATE moved ``k`` steps of ``step_mm`` along the shaft (the target stays)."""
    shift = np.array([step_mm * k, 0.0])
    return SurrogateState(STATE.visible_tip_mm + shift, STATE.true_tip_mm + shift,
                          STATE.direction, 15.0, True, 0.0, np.array([30.0, 12.0]))  # fmt: skip


def errors_along(results, states) -> np.ndarray:
    return np.array([r.tip_mm[0] - s.visible_tip_mm[0] if r.detected else np.nan
                     for r, s in zip(results, states, strict=True)])  # fmt: skip


def test_a_still_frame_keeps_the_error_of_the_last_frame_that_moved():
    """A stalled needle in still tissue shows nearly the same frame: the error stays at its
    anchor plus a recorded deviation, and the still chain keeps a detection a detection; an
    AR(1) error (rho 0.9 here) would wander over the run instead."""
    still = {"p_detect_after_hit": 1.0, "p_detect_after_miss": 0.0,
             "deviations": [[0.01, 0.0], [-0.01, 0.0]]}  # fmt: skip
    m = model(p_hit=1.0, p_miss=1.0, rho=0.9, still=still)
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(0))
    states = [moved(k, 0.5) for k in range(20)] + [moved(19, 0.5)] * 300  # moves, then stalls
    e = errors_along([sensor.tip(st) for st in states], states)
    anchor = e[19]
    assert np.all(np.isclose(np.abs(e[20:] - anchor), 0.01))
    assert np.std(np.diff(e[:20])) > 0.05  # while it moved, the error changed
    # without a still model the same run wanders as AR(1)
    free = SurrogateSensor(model(p_hit=1.0, p_miss=1.0, rho=0.9), "gelatin",
                           np.random.default_rng(0))  # fmt: skip
    e_free = errors_along([free.tip(st) for st in states], states)
    assert np.ptp(e_free[20:]) > 0.3


def test_a_still_frame_after_misses_takes_its_first_detection_as_the_anchor():
    still = {"p_detect_after_hit": 1.0, "p_detect_after_miss": 0.2, "deviations": [[0.0, 0.0]]}
    m = model(p_hit=0.0, p_miss=0.0, still=still)  # every moving frame misses
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(1))
    states = [moved(k, 0.5) for k in range(5)] + [moved(4, 0.5)] * 200
    e = errors_along([sensor.tip(st) for st in states], states)
    assert np.all(np.isnan(e[:5]))
    first = int(np.argmax(~np.isnan(e)))
    assert 5 <= first < 40 and np.all(e[first:] == e[first])


def test_a_small_motion_below_the_threshold_is_still_and_above_it_is_not():
    sensor = SurrogateSensor(model(), "gelatin", np.random.default_rng(0))
    sensor.tip(moved(0, 0.0))
    sensor.tip(moved(1, 0.5 * STILL_MM))
    assert sensor.still
    sensor.tip(moved(2, 2 * STILL_MM))
    assert not sensor.still


def test_the_target_is_anchored_on_a_still_frame():
    m = model()
    m["media"]["pooled"]["target"]["still"] = {"p_detect_after_hit": 1.0,
                                               "p_detect_after_miss": 1.0,
                                               "deviations": [[0.0, 0.0]]}  # fmt: skip
    sensor = SurrogateSensor(m, "agar", np.random.default_rng(3))
    got = []
    for _ in range(100):  # the tip's call notes whether the frame is still, as in the env
        sensor.tip(moved(0, 0.0))
        got.append(sensor.target(np.array([10.0, 20.0])))
    assert all(np.array_equal(g, got[1]) for g in got[2:])


def test_a_short_shaft_takes_its_length_bin_s_errors():
    m = model(p_hit=1.0, p_miss=1.0, rho=0.0)
    short = {"along": {"bias": 0.5, "scale_lo": 0.01, "scale_hi": 0.01, "df": 50.0},
             "across": {"bias": 0.0, "scale_lo": 0.01, "scale_hi": 0.01, "df": 50.0}}  # fmt: skip
    m["media"]["pooled"]["in_plane"]["by_length"] = [short] + [None] * (NBINS - 1)
    st = SurrogateState(STATE.visible_tip_mm, STATE.true_tip_mm, STATE.direction, 1.0, True, 0.0)
    e_short = np.array([r.tip_mm[0] - 20.0 for r in draws(m, 500, st)])
    e_long = np.array([r.tip_mm[0] - 20.0 for r in draws(m, 500)])  # 15 mm: the kind's fit
    assert np.median(e_short) == pytest.approx(0.5, abs=0.01)
    assert np.median(e_long) == pytest.approx(0.1, abs=0.03)


def test_a_model_of_an_older_version_asks_to_be_fitted_again():
    m = model()
    m["version"] = 1
    with pytest.raises(ValueError, match="fit-surrogate"):
        SurrogateSensor(m, "gelatin", np.random.default_rng(0))


def test_the_fit_recovers_the_still_frames_chain_and_anchor():
    still = {"p_detect_after_hit": 0.97, "p_detect_after_miss": 0.1,
             "deviations": [[0.02, 0.0], [-0.02, 0.01]]}  # fmt: skip
    truth = model(p_hit=0.9, p_miss=0.3, rho=0.3, still=still)
    rows = []
    for ep in range(30):
        sensor = SurrogateSensor(truth, "gelatin", np.random.default_rng(200 + ep))
        states = [moved(k, 0.3) for k in range(30)] + [moved(29, 0.3)] * 120
        for f, st in enumerate(states):
            r = sensor.tip(st)
            e = (r.tip_mm - st.visible_tip_mm) if r.detected else (np.nan, np.nan)
            rows.append({"episode": ep, "frame": f, "medium": "gelatin", "kind": "in_plane",
                         "length_mm": 15.0, "detected": r.detected, "along_mm": e[0],
                         "across_mm": e[1], "angle_error_deg": np.nan,
                         "tip_x_mm": st.true_tip_mm[0], "tip_y_mm": st.true_tip_mm[1],
                         "target_x_mm": 30.0, "target_y_mm": 12.0, "target_detected": False,
                         "target_dx_mm": np.nan, "target_dy_mm": np.nan})  # fmt: skip
    add_motion(rows)
    fitted = fit_model(rows)["media"]["gelatin"]["in_plane"]
    assert fitted["still"]["p_detect_after_hit"] == pytest.approx(0.97, abs=0.02)
    assert fitted["still"]["p_detect_after_miss"] == pytest.approx(0.1, abs=0.07)
    dev = np.array(fitted["still"]["deviations"])
    assert set(map(tuple, dev.round(3))) == {(0.02, 0.0), (-0.02, 0.01)}
    assert fitted["rho"] == pytest.approx(0.3, abs=0.1)  # from the frames that moved
