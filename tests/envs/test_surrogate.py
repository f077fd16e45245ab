"""sensing=surrogate: the fitted error model, its sensor, the fit's round trip, the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import norm

import needle_gym  # noqa: F401
from needle_gym.envs.surrogate import STILL_MM, SurrogateSensor, SurrogateState, load_surrogate
from needle_gym.envs.surrogate_fit import (
    ANGLE_BINS_DEG,
    GAP_BINS_MM,
    LENGTH_BINS_MM,
    QUANTILE_LEVELS,
    add_motion,
    fit_model,
    read_frames,
)
from needle_gym.envs.surrogate_plots import stationary_detection
from needle_gym.io import write_csv

NBINS = len(LENGTH_BINS_MM)
NORMAL = norm.ppf(QUANTILE_LEVELS)  # the unit normal's quantiles at the model's levels


def cell(p_hit=0.9, p_miss=0.2, bias=(0.1, -0.05), scale=(0.2, 0.1), df=6.0, rho=0.7,
         outlier_rate=0.0, outliers=(), still=None):  # fmt: skip
    return {"p_detect_after_hit": [p_hit] * NBINS, "p_detect_after_miss": [p_miss] * NBINS,
            "along": {"bias": bias[0], "scale_lo": scale[0], "scale_hi": scale[0], "df": df},
            "across": {"bias": bias[1], "scale_lo": scale[1], "scale_hi": scale[1], "df": df},
            "rho": rho, "still": still, "along_shift_by_angle": [0.0] * len(ANGLE_BINS_DEG),
            "outlier_rate": outlier_rate, "outliers": [list(o) for o in outliers]}  # fmt: skip


def target_model(p_detect=0.8, bias=(0.1, 0.0), std=(0.2, 0.2), rho=0.0, by_gap=None) -> dict:
    """A target whose (along, across) errors are Gaussian: their quantiles at the levels."""
    return {"p_detect": p_detect, "rho": rho,
            "along_q": (bias[0] + std[0] * NORMAL).tolist(),
            "across_q": (bias[1] + std[1] * NORMAL).tolist(),
            "by_gap": by_gap or [None] * len(GAP_BINS_MM)}  # fmt: skip


def model(**kw) -> dict:
    hidden = {**cell(), "p_detect_after_hit": 0.3, "p_detect_after_miss": 0.02}
    medium = {"in_plane": cell(**kw), "crossing": cell(**kw), "hidden": hidden,
              "angle": {"bias": 0.5, "std": 0.2}, "target": target_model()}
    return {"version": 3, "length_bins_mm": list(LENGTH_BINS_MM),
            "angle_bins_deg": list(ANGLE_BINS_DEG), "gap_bins_mm": list(GAP_BINS_MM),
            "quantile_levels": list(QUANTILE_LEVELS), "media": {"pooled": medium}}


STATE = SurrogateState(np.array([20.0, 12.0]), np.array([20.0, 12.0]), np.array([1.0, 0.0]),
                       15.0, True, 0.0)  # fmt: skip
STATE_30 = SurrogateState(STATE.visible_tip_mm, STATE.true_tip_mm, STATE.direction, 15.0, True,
                          30.0)  # fmt: skip  (the shaft's angle only picks the bias's angle bin)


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


def target_draws(m: dict, n: int, state: SurrogateState, seed: int = 1) -> list:
    sensor = SurrogateSensor(m, "agar", np.random.default_rng(seed))
    out = []
    for _ in range(n):  # the tip's call notes the shaft's direction and the gap, as in the env
        sensor.tip(state)
        out.append(sensor.target(state.target_mm))
    return out


def test_the_target_is_detected_at_its_rate_with_its_noise_in_the_shaft_s_frame():
    """The error (0.1 along, 0 across) turns with the shaft: along +y here, so the centre sits
    0.1 mm below the truth; its spread is the quantiles' normal one."""
    down = SurrogateState(np.array([20.0, 12.0]), np.array([20.0, 12.0]), np.array([0.0, 1.0]),
                          15.0, True, 90.0, np.array([10.0, 20.0]))  # fmt: skip
    got = target_draws(model(), 20_000, down)
    found = np.array([g for g in got if g is not None])
    assert len(found) / len(got) == pytest.approx(0.8, abs=0.01)
    assert found.mean(axis=0) == pytest.approx([10.0, 20.1], abs=0.01)
    assert found.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.05)


def tip_at(x_mm: float) -> SurrogateState:
    """A shaft along +x with its tip at ``x_mm``, the target at (30, 20)."""
    tip = np.array([x_mm, 20.0])
    return SurrogateState(tip, tip, np.array([1.0, 0.0]), 15.0, True, 0.0, np.array([30.0, 20.0]))


def test_the_target_s_error_and_detection_follow_the_gap_to_the_tip():
    """A tip in the lesion (gap 0.2 mm) takes that bin's cell: the centre dragged back 0.5 mm
    towards the entry and found less often; far from it, the overall quantiles."""
    m = model()
    near = target_model(p_detect=0.5, bias=(-0.5, 0.0), std=(0.05, 0.05))
    gap_bin = int(np.searchsorted(GAP_BINS_MM, 0.2, side="right") - 1)
    m["media"]["pooled"]["target"]["by_gap"][gap_bin] = near
    close = np.array([g for g in target_draws(m, 5000, tip_at(29.8)) if g is not None])
    far = np.array([g for g in target_draws(m, 5000, tip_at(10.0)) if g is not None])
    assert len(close) / 5000 == pytest.approx(0.5, abs=0.03)
    assert np.median(close[:, 0]) == pytest.approx(29.5, abs=0.01)
    assert len(far) / 5000 == pytest.approx(0.8, abs=0.03)
    assert np.median(far[:, 0]) == pytest.approx(30.1, abs=0.02)


def test_the_target_s_error_is_correlated_frame_to_frame_as_fitted():
    target = target_model(p_detect=1.0, rho=0.8)
    m = model()
    m["media"]["pooled"]["target"] = target
    moving = [SurrogateState(None, np.array([0.1 * k, 0.0]), np.array([1.0, 0.0]), 0.0, False,
                             0.0, np.array([50.0, 0.0])) for k in range(5000)]  # fmt: skip
    sensor = SurrogateSensor(m, "agar", np.random.default_rng(4))
    e = []
    for st in moving:
        sensor.tip(st)
        e.append(sensor.target(st.target_mm)[0] - 50.0)
    assert np.corrcoef(e[:-1], e[1:])[0, 1] == pytest.approx(0.8, abs=0.04)


def synthetic_rows(m: dict, episodes: int = 60, frames: int = 150,
                   state: SurrogateState = STATE) -> list[dict]:  # fmt: skip
    rows = []
    for ep in range(episodes):
        sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(100 + ep))
        for f in range(frames):
            r = sensor.tip(state)
            e = (r.tip_mm - state.visible_tip_mm) if r.detected else (np.nan, np.nan)
            rows.append({"episode": ep, "frame": f, "medium": "gelatin", "kind": "in_plane",
                         "length_mm": 15.0, "angle_deg": 30.0, "detected": r.detected,
                         "tip_x_mm": 20.0, "tip_y_mm": 12.0, "target_x_mm": 30.0,
                         "target_y_mm": 12.0, "along_mm": e[0],
                         "across_mm": e[1], "angle_error_deg": r.angle_deg if r.detected
                         else np.nan, "target_detected": False, "target_covered": False,
                         "target_dx_mm": np.nan, "target_dy_mm": np.nan})  # fmt: skip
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
                         "length_mm": 15.0, "angle_deg": 0.0, "detected": r.detected,
                         "along_mm": e[0],
                         "across_mm": e[1], "angle_error_deg": np.nan,
                         "tip_x_mm": st.true_tip_mm[0], "tip_y_mm": st.true_tip_mm[1],
                         "target_x_mm": 30.0, "target_y_mm": 12.0, "target_detected": False,
                         "target_covered": False, "target_dx_mm": np.nan,
                         "target_dy_mm": np.nan})  # fmt: skip
    add_motion(rows)
    fitted = fit_model(rows)["media"]["gelatin"]["in_plane"]
    assert fitted["still"]["p_detect_after_hit"] == pytest.approx(0.97, abs=0.02)
    assert fitted["still"]["p_detect_after_miss"] == pytest.approx(0.1, abs=0.07)
    dev = np.array(fitted["still"]["deviations"])
    assert set(map(tuple, dev.round(3))) == {(0.02, 0.0), (-0.02, 0.01)}
    assert fitted["rho"] == pytest.approx(0.3, abs=0.1)  # from the frames that moved


def target_rows(m: dict, gaps_mm: list[float], seed: int, covered_below_mm: float = -np.inf
                ) -> list[dict]:
    """Frames of one episode whose tip walks to the given gaps before the target at (30, 20),
    its shaft along +x, measured by the model's sensor; at gaps below ``covered_below_mm`` the
    needle covers the target."""
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(seed))
    rows = []
    for f, gap in enumerate(gaps_mm):
        st = tip_at(30.0 - gap)
        sensor.tip(st)
        covered = bool(gap < covered_below_mm)
        centre = sensor.target(st.target_mm, covered=covered)
        d = (centre - st.target_mm) if centre is not None else (np.nan, np.nan)
        rows.append({"episode": seed, "frame": f, "medium": "gelatin", "kind": "hidden",
                     "length_mm": 0.0, "angle_deg": 0.0, "detected": False, "along_mm": np.nan,
                     "across_mm": np.nan, "angle_error_deg": np.nan,
                     "tip_x_mm": st.true_tip_mm[0], "tip_y_mm": 20.0, "target_x_mm": 30.0,
                     "target_y_mm": 20.0, "target_detected": centre is not None,
                     "target_covered": covered, "target_dx_mm": d[0],
                     "target_dy_mm": d[1]})  # fmt: skip
    return rows


def test_the_fit_recovers_the_target_s_cells_per_gap_and_its_correlation():
    truth = model()
    truth["media"]["pooled"]["target"] = target_model(p_detect=0.9, bias=(0.1, 0.0), rho=0.6)
    near = target_model(p_detect=0.6, bias=(-0.4, 0.05), std=(0.1, 0.05))
    gap_bin = int(np.searchsorted(GAP_BINS_MM, 0.2, side="right") - 1)
    truth["media"]["pooled"]["target"]["by_gap"][gap_bin] = near
    rows = []
    for ep in range(40):  # the approach from 12 mm, then 100 frames in the lesion (moving)
        gaps = list(np.linspace(12.0, 6.0, 100)) + list(0.2 + 0.02 * np.sin(np.arange(100)))
        rows += target_rows(truth, gaps, seed=ep)
    add_motion(rows)
    fitted = fit_model(rows)["media"]["gelatin"]["target"]
    cell = fitted["by_gap"][gap_bin]
    levels = np.array(QUANTILE_LEVELS)
    mid = (levels > 0.04) & (levels < 0.96)
    assert cell["p_detect"] == pytest.approx(0.6, abs=0.03)
    assert np.array(cell["along_q"])[mid] == pytest.approx((-0.4 + 0.1 * NORMAL)[mid], abs=0.03)
    far_bin = int(np.searchsorted(GAP_BINS_MM, 8.0, side="right") - 1)
    assert np.median(fitted["by_gap"][far_bin]["along_q"]) == pytest.approx(0.1, abs=0.03)
    assert fitted["rho"] == pytest.approx(0.6, abs=0.08)


def test_the_fit_shifts_the_along_bias_per_angle_bin():
    truth = model(p_hit=1.0, p_miss=1.0, rho=0.0, bias=(0.0, 0.0))
    steep = SurrogateState(STATE.visible_tip_mm, STATE.true_tip_mm, STATE.direction, 15.0, True,
                           55.0)  # fmt: skip
    shallow_rows = synthetic_rows(truth, episodes=20)
    shifted = model(p_hit=1.0, p_miss=1.0, rho=0.0, bias=(0.1, 0.0))
    steep_rows = [{**r, "episode": r["episode"] + 100, "angle_deg": 55.0}
                  for r in synthetic_rows(shifted, episodes=20, state=steep)]  # fmt: skip
    fitted = fit_model(shallow_rows + steep_rows)["media"]["gelatin"]["in_plane"]
    shifts = fitted["along_shift_by_angle"]
    steep_bin = int(np.searchsorted(ANGLE_BINS_DEG, 55.0, side="right") - 1)
    shallow_bin = int(np.searchsorted(ANGLE_BINS_DEG, 30.0, side="right") - 1)
    assert shifts[steep_bin] - shifts[shallow_bin] == pytest.approx(0.1, abs=0.02)
    # and the sensor applies its bin's shift
    fitted_model = fit_model(shallow_rows + steep_rows)
    e_steep = [r.tip_mm[0] - 20.0 for r in draws(fitted_model, 3000, steep)]
    e_shallow = [r.tip_mm[0] - 20.0 for r in draws(fitted_model, 3000, STATE_30)]
    assert np.median(e_steep) - np.median(e_shallow) == pytest.approx(0.1, abs=0.02)


@pytest.mark.parametrize("column", ["angle_deg", "target_covered"])
def test_frames_recorded_before_version_3_are_refused_with_what_to_do(tmp_path, column):
    old = [{k: v for k, v in r.items() if k != column}
           for r in target_rows(model(), [5.0, 4.0], seed=0)]  # fmt: skip
    write_csv(tmp_path / "frames.csv", old)
    with pytest.raises(ValueError, match=f"no {column} column.*record them again"):
        read_frames(str(tmp_path / "frames.csv"))


def test_frames_read_back_keep_which_ones_the_needle_covered(tmp_path):
    rows = target_rows(model(), [5.0, 4.0, 0.5], seed=0, covered_below_mm=1.0)
    write_csv(tmp_path / "frames.csv", rows)
    assert [r["target_covered"] for r in read_frames(str(tmp_path / "frames.csv"))] == \
        [False, False, True]


def test_a_covered_target_is_not_detected_and_breaks_the_hit_chain():
    m = model()
    m["media"]["pooled"]["target"] = target_model(p_detect=1.0)
    sensor = SurrogateSensor(m, "gelatin", np.random.default_rng(0))
    st = tip_at(25.0)
    sensor.tip(st)
    assert sensor.target(st.target_mm) is not None
    assert sensor.target(st.target_mm, covered=True) is None
    assert not sensor.target_detected_before


def test_the_fit_leaves_out_the_frames_the_needle_covered():
    truth = model()
    truth["media"]["pooled"]["target"] = target_model(p_detect=0.9, bias=(0.1, 0.0))
    rows = []
    for ep in range(30):  # the approach, then 100 frames with the needle on the target
        gaps = list(np.linspace(12.0, 1.0, 100)) + list(0.3 + 0.02 * np.sin(np.arange(100)))
        rows += target_rows(truth, gaps, seed=ep, covered_below_mm=0.9)
    add_motion(rows)
    fitted = fit_model(rows)["media"]["gelatin"]["target"]
    assert fitted["p_detect"] == pytest.approx(0.9, abs=0.03)  # not diluted by the covered half
    covered_bin = int(np.searchsorted(GAP_BINS_MM, 0.3, side="right") - 1)
    assert fitted["by_gap"][covered_bin] is None  # no uncovered frame there


def test_recording_in_two_processes_gives_the_frames_of_one():
    from needle_gym.envs.surrogate_fit import record_frames

    scenarios = ["default", "steep"]
    serial = record_frames(scenarios, episodes=1, progress=False)
    parallel = record_frames(scenarios, episodes=1, progress=False, workers=2)
    assert {r["episode"] for r in serial} == {0, 1}
    assert len(parallel) == len(serial)
    for a, b in zip(serial, parallel, strict=True):
        assert a.keys() == b.keys()
        assert all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a), (a, b)


def test_recording_refuses_no_workers():
    from needle_gym.envs.surrogate_fit import record_frames

    with pytest.raises(ValueError, match="workers must be at least 1"):
        record_frames(["default"], episodes=1, workers=0)


@pytest.mark.parametrize("sensing", ["surrogate", "image"])
def test_no_target_is_detected_while_the_needle_covers_it(sensing):
    env = gym.make("NeedleInsert-v0", medium="gelatin", env={"sensing": sensing})
    env.reset(seed=3)
    covered = detected_while_covered = 0
    for _ in range(160):
        _, _, term, trunc, info = env.step(np.array([0.6], dtype=np.float32))
        if info["target_detector"]["covered"]:
            covered += 1
            detected_while_covered += info["target_detector"]["detected"]
        if term or trunc:
            break
    assert covered > 0  # the needle reached the tracked target
    assert detected_while_covered == 0
