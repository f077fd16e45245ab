"""Localizer: synthetic speckle frames with a bright needle of known tip (never the real data)."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import cv2
import numpy as np
import pytest

from needle_gym.config import LOCALIZER_MODES, LocalizerConfig
from needle_gym.geometry import axis_direction
from needle_gym.localization.localizer import (
    STEP_NAMES,
    Localizer,
    gabor_kernel,
    gabor_response,
    gabor_response_0,
    gabor_response_direct,
    kapur_threshold,
    level_crossing,
    otsu_threshold,
    tip_probability,
)

PIXEL_MM = 0.08


WALL_PX = LocalizerConfig().wall_offset_mm / PIXEL_MM
# the synthetic line ends in a hard step, whose blurred end sits at level 0.5 (the default
# tip_level is calibrated on the renderer's log-compressed frames)
CFG = LocalizerConfig(tip_level=0.5)


def run_steps_in_threads(loc: Localizer, states: list) -> None:
    """Run every frame's twelve steps in its own thread, all at once."""

    def run(st):
        for _, step in loc.steps():
            step(st)

    threads = [threading.Thread(target=run, args=(st,)) for st in states]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def frame(rng, angle_deg, tip, length_px=220.0, contrast=1.0, needle=True, shape=(480, 640)):
    """Speckle-like background (smoothed Rayleigh) plus a Gaussian-profile segment: the front-wall
    echo, ``WALL_PX`` toward the probe from the axis that ends at ``tip``."""
    h, w = shape
    speck = np.abs(rng.normal(size=shape) + 1j * rng.normal(size=shape)).astype(np.float32)
    img = 80.0 * cv2.GaussianBlur(speck, (0, 0), 1.2)
    if needle:
        d = axis_direction(angle_deg)
        yy, xx = np.mgrid[0:h, 0:w].astype(float)
        up = np.array([-d[1], d[0]]) * (1.0 if d[0] < 0 else -1.0)  # normal toward -y
        wall = np.asarray(tip, float) + WALL_PX * up
        rel = np.stack([xx - wall[0], yy - wall[1]], -1)
        s, t = rel @ d, rel @ np.array([-d[1], d[0]])
        on = (s <= 0) & (s >= -length_px)
        img = img + contrast * 150.0 * np.exp(-0.5 * (t / 1.3) ** 2) * on
    return np.clip(img, 0, 255).astype(np.uint8)


def tip_for(angle_deg):
    a = np.deg2rad(angle_deg)
    return np.array([320 + 110 * np.cos(a), 190 + 150 * np.sin(a)])


ANGLES = [8.0, 25.0, 40.0, 70.0, 110.0, 140.0, 160.0, 172.0]


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
@pytest.mark.parametrize("angle", ANGLES)
def test_tip_and_angle_with_a_reference(mode, angle):
    rng = np.random.default_rng(int(angle))
    tip = tip_for(angle)
    loc = Localizer(CFG, mode=mode, pixel_mm=PIXEL_MM)
    img = frame(rng, angle, tip)
    t0 = time.perf_counter()
    res = loc.localize(img, reference_angle_deg=angle + 4.0)  # a bit off
    wall_ms = (time.perf_counter() - t0) * 1e3
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) < 5.0  # 0.4 mm
    assert abs(res.angle_deg - angle) < 1.0
    np.testing.assert_allclose(res.tip_mm, res.tip_px * PIXEL_MM)
    # Table I's steps in order, each timed in ms: together within the call, and most of it
    assert list(res.step_ms) == list(STEP_NAMES)
    assert 0.3 * wall_ms <= sum(res.step_ms.values()) <= wall_ms
    assert res.roi_polygon_px.shape == (4, 2)
    assert cv2.pointPolygonTest(res.roi_polygon_px.astype(np.float32), tuple(tip), False) > 0
    assert 0.0 < res.confidence <= 1.0 and res.reason == ""


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
@pytest.mark.parametrize("angle", [30.0, 150.0, 172.0])
def test_angle_estimated_by_the_gabor_bank_when_no_reference(mode, angle):
    rng = np.random.default_rng(100 + int(angle))
    tip = tip_for(angle)
    res = Localizer(CFG, mode=mode).localize(frame(rng, angle, tip))
    assert res.detected, res.reason
    assert abs(res.angle_deg - angle) < 1.0  # and the side: the insertion goes deeper
    assert np.linalg.norm(res.tip_px - tip) < 5.0  # 0.4 mm


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_needle_free_frames_are_not_detected(mode):
    loc = Localizer(CFG, mode=mode)
    for seed in range(4):
        rng = np.random.default_rng(200 + seed)
        img = frame(rng, 30.0, None, needle=False)
        for ref in (30.0, None):
            res = loc.localize(img, ref)
            assert not res.detected and res.reason and res.tip_px is None


def test_fast_mode_uses_an_explicit_prior_and_stays_deterministic():
    rng = np.random.default_rng(7)
    tip = tip_for(35.0)
    img = frame(rng, 35.0, tip)
    loc = Localizer(CFG, mode="fast")
    first = loc.localize(img)
    with_prior = loc.localize(img, prior=first)  # no reference: the prior's angle is used
    assert with_prior.detected
    assert np.linalg.norm(with_prior.tip_px - tip) < 5.0  # 0.4 mm
    again = loc.localize(img, prior=first)
    np.testing.assert_array_equal(with_prior.tip_px, again.tip_px)
    # a prior elsewhere in the frame does not stop the full search
    moved = frame(np.random.default_rng(8), 150.0, tip_for(150.0))
    res = loc.localize(moved, 150.0, prior=first)
    assert res.detected and np.linalg.norm(res.tip_px - tip_for(150.0)) < 5.0  # 0.4 mm


def test_interleaved_steps_in_threads_equal_the_sequential_run():
    rng = np.random.default_rng(9)
    frames = [frame(rng, a, tip_for(a)) for a in (20.0, 120.0, 165.0)]
    loc = Localizer(CFG, mode="faithful")
    expected = [loc.localize(f, a) for f, a in zip(frames, (20.0, 120.0, 165.0), strict=True)]
    states = [loc.start(f, a) for f, a in zip(frames, (20.0, 120.0, 165.0), strict=True)]
    assert [name for name, _ in loc.steps()] == list(STEP_NAMES)
    run_steps_in_threads(loc, states)
    for st, exp in zip(states, expected, strict=True):
        got = loc.finish(st)
        np.testing.assert_array_equal(got.tip_px, exp.tip_px)
        assert got.angle_deg == exp.angle_deg


def _needle_image(angle=30.0):
    return frame(np.random.default_rng(11), angle, tip_for(angle))


@pytest.mark.parametrize(
    "convert",
    [
        lambda a: a.astype(np.uint16) * 257,
        lambda a: a.astype(np.float64) / 255.0,
        lambda a: a.astype(np.float32) * 1000.0 - 5.0,
        lambda a: np.repeat(a[..., None], 3, axis=2),
        lambda a: a[..., None],
        lambda a: np.where(np.arange(a.size).reshape(a.shape) % 97 == 0, np.nan, a / 255.0),
    ],
    ids=["uint16", "float01", "float_offset", "rgb", "hw1", "nan_pixels"],
)
def test_supported_input_types_give_the_same_detection(convert):
    img = _needle_image()
    res = Localizer(CFG, mode="fast").localize(convert(img), 30.0)
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip_for(30.0)) < 5.0  # 0.4 mm


@pytest.mark.parametrize(
    "img, words",
    [
        (np.zeros((480, 640), np.uint8), "constant"),
        (np.full((480, 640), 255, np.uint8), "constant"),
        (np.full((100, 120, 3), 0.4), "constant"),
        (np.full((60, 80), np.nan), "constant"),
        (np.random.default_rng(0).integers(0, 255, (12, 12)).astype(np.uint8), "smaller"),
    ],
    ids=["black", "white", "constant_rgb", "all_nan", "tiny"],
)
def test_degenerate_inputs_are_not_detected_with_a_reason(img, words):
    for mode in LOCALIZER_MODES:
        res = Localizer(CFG, mode=mode).localize(img, 30.0)
        assert not res.detected and words in res.reason
        assert res.tip_px is None and res.angle_deg is None and res.confidence == 0.0


def test_very_large_frame_is_handled():
    rng = np.random.default_rng(12)
    tip = np.array([1400.0, 1100.0])
    img = frame(rng, 25.0, tip, length_px=600.0, shape=(1600, 2000))
    res = Localizer(CFG, mode="fast").localize(img, 25.0)
    assert res.detected and np.linalg.norm(res.tip_px - tip) < 5.0  # 0.4 mm


@pytest.mark.parametrize("bad, exc", [([[1, 2], [3, 4]], TypeError), (None, TypeError),
                                      (np.zeros(100), ValueError),
                                      (np.zeros((4, 4, 4, 4)), ValueError),
                                      (np.zeros((50, 50, 2)), ValueError)])
def test_only_non_arrays_and_wrong_shapes_raise(bad, exc):
    with pytest.raises(exc, match="image"):
        Localizer().localize(bad)


def test_gabor_kernel_responds_most_along_its_angle():
    img = np.zeros((101, 101), np.float32)
    for angle in (20.0, 100.0, 172.0):
        img[:] = 0
        d = axis_direction(angle)
        p0, p1 = 50 - 40 * d, 50 + 40 * d
        cv2.line(img, tuple(np.round(p0).astype(int)), tuple(np.round(p1).astype(int)), 1.0, 2)
        scores = {a: gabor_response(img, gabor_kernel(LocalizerConfig(), a, PIXEL_MM))[50, 50]
                  for a in (angle, angle + 30.0, angle + 90.0)}
        assert max(scores, key=scores.get) == angle
        assert abs(gabor_kernel(LocalizerConfig(), angle, PIXEL_MM).sum()) < 1e-4  # zero mean


def test_kapur_cuts_above_otsu_on_a_small_bright_class():
    rng = np.random.default_rng(13)
    bg = np.clip(rng.gamma(2.0, 12.0, 20000), 1, 255)  # long-tailed speckle response
    fg = np.clip(rng.normal(200, 10, 150), 1, 255)  # a few needle pixels
    hist = np.bincount(np.r_[bg, fg].astype(int), minlength=256).astype(float)
    t_otsu, t_kapur = otsu_threshold(hist), kapur_threshold(hist)
    assert t_kapur > t_otsu
    assert np.mean(bg > t_kapur) < np.mean(bg > t_otsu)  # fewer speckle pixels kept
    assert np.mean(fg > t_kapur) > 0.95
    assert otsu_threshold(np.zeros(256)) == 0.0 == kapur_threshold(np.zeros(256))


def test_tip_probability_peaks_at_the_end_of_the_run_despite_a_gap():
    strip = np.zeros((21, 120), np.uint8)
    strip[9:12, 10:80] = 1
    strip[9:12, 40:43] = 0  # a short gap is not an end
    strip[2, 95:98] = 1  # speckle off the axis
    prob, end = tip_probability(strip, np.full(120, 10.0), sigma_px=3.0, window_px=15)
    assert abs(prob.sum() - 1.0) < 1e-9
    r, c = np.unravel_index(np.argmax(prob), prob.shape)
    assert c == 79 and r == 10
    assert end[79] > 0.9 and end[39] < 0.3


def test_level_crossing_finds_a_blurred_step_end():
    u = np.arange(200, dtype=float)
    for true_end in (80.3, 121.7):
        profile = 20 + 180 * 0.5 * (1 - np.tanh((u - true_end) / 3.0))
        est = level_crossing(profile, int(true_end) + 2, 20)
        assert abs(est - true_end) < 0.3
        # a lower level sits further out, where tanh falls to that fraction
        est_low = level_crossing(profile, int(true_end) + 2, 20, level=0.25)
        assert abs(est_low - (true_end + 3.0 * np.arctanh(0.5))) < 0.3


def test_separable_zero_degree_gabor_equals_the_2d_kernel():
    img = np.random.default_rng(14).random((70, 230)).astype(np.float32) * 255
    cfg = LocalizerConfig()
    ref = gabor_response(img, gabor_kernel(cfg, 0.0, PIXEL_MM))
    np.testing.assert_allclose(gabor_response_0(img, cfg, PIXEL_MM), ref, atol=1e-3 * ref.max())


def test_tip_probability_ignores_ends_before_first_col():
    strip = np.zeros((21, 120), np.uint8)
    strip[9:12, 5:30] = 1  # clutter near the entry
    strip[9:12, 45:90] = 1  # the shaft
    prob, _ = tip_probability(strip, np.full(120, 10.0), 3.0, 15)
    assert np.unravel_index(np.argmax(prob), prob.shape)[1] == 89
    strip[9:12, 45:90] = 0
    strip[9:12, 60:62] = 1
    prob, end = tip_probability(strip, np.full(120, 10.0), 3.0, 15, first_col=40)
    assert end[:40].max() == 0.0 and np.unravel_index(np.argmax(prob), prob.shape)[1] >= 40


def test_tip_end_prefers_the_shaft_end_near_stage_1_over_a_fragment_past_it():
    from needle_gym.localization.types import FrameState

    strip = np.zeros((21, 160), np.uint8)
    strip[9:12, 10:90] = 1  # the shaft; stage 1's line ends at column 90
    strip[9:12, 97:115] = 1  # a speckle fragment on the axis, past a short gap
    prob, end = tip_probability(strip, np.full(160, 10.0), sigma_px=3.0, window_px=15)
    assert np.unravel_index(np.argmax(prob), prob.shape)[1] == 114  # the deepest end wins alone
    loc = Localizer(LocalizerConfig(), pixel_mm=PIXEL_MM)
    st = FrameState(raw=strip, reference_angle_deg=None, prior=None)
    assert loc._best_end(st, prob, end, last=90 + 15) == 89
    # stage 1 stopped short (no clear end near it): the most probable end anywhere
    assert loc._best_end(st, prob, end, last=40) == 114


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_wall_offset_moves_the_tip_from_the_echo_to_the_axis(mode):
    angle, tip = 30.0, tip_for(30.0)
    img = frame(np.random.default_rng(15), angle, tip)  # the echo line ends at ``tip``
    off_mm = 0.4
    base = Localizer(LocalizerConfig(wall_offset_mm=0.0), mode=mode).localize(img, angle)
    moved = Localizer(LocalizerConfig(wall_offset_mm=off_mm), mode=mode).localize(img, angle)
    assert base.detected and moved.detected
    shift = (moved.tip_px - base.tip_px) * PIXEL_MM
    d = axis_direction(angle)
    away = np.array([-d[1], d[0]])  # the normal pointing deeper (+y), away from the probe
    assert away[1] > 0 and abs(shift @ away - off_mm) < 0.02 and abs(shift @ d) < 0.02


def test_short_lines_are_rejected_by_min_length():
    tip = tip_for(30.0)
    img = frame(np.random.default_rng(16), 30.0, tip, length_px=40.0)  # 3.2 mm of needle
    res = Localizer(LocalizerConfig(min_length_mm=5.0), mode="fast").localize(img, 30.0)
    assert not res.detected and "min_length_mm" in res.reason


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_a_short_line_from_the_planned_entry_is_a_needle_when_the_option_is_on(mode):
    tip = tip_for(30.0)
    img = frame(np.random.default_rng(16), 30.0, tip, length_px=40.0)  # 3.2 mm of needle
    entry = tip - 40.0 * axis_direction(30.0)
    on = Localizer(replace(CFG, entry_min_length_mm=2.0), mode=mode)
    res = on.localize(img, 30.0, entry_px=entry)
    assert res.detected and np.hypot(*(res.tip_px - tip)) < 3.0
    # the same line far from the planned entry is what a speckle chain would be: refused
    far = on.localize(img, 30.0, entry_px=entry + np.array([0.0, 150.0]))  # 12 mm off
    assert not far.detected and "min_length_mm=5" in far.reason
    # the option off (the default), or no entry known: refused as before
    off = Localizer(CFG, mode=mode).localize(img, 30.0, entry_px=entry)
    assert not off.detected and "min_length_mm" in off.reason
    assert not on.localize(img, 30.0).detected


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_a_short_line_from_the_entry_needs_more_contrast_than_a_long_one(mode):
    tip, d = tip_for(30.0), axis_direction(30.0)
    on = replace(CFG, entry_min_length_mm=2.0)
    # a faint 3.2 mm line (contrast about 5): above min_line_contrast, under the entry rule's
    img = frame(np.random.default_rng(16), 30.0, tip, length_px=40.0, contrast=0.25)
    res = Localizer(on, mode=mode).localize(img, 30.0, entry_px=tip - 40.0 * d)
    assert not res.detected and "entry_min_line_contrast=5.5" in res.reason
    loose = Localizer(replace(on, entry_min_line_contrast=4.0), mode=mode)
    res = loose.localize(img, 30.0, entry_px=tip - 40.0 * d)
    assert res.detected and np.hypot(*(res.tip_px - tip)) * PIXEL_MM < 1.0  # a faint tip
    # the same faint echo along 17.6 mm of shaft is a needle under the usual contrast
    img = frame(np.random.default_rng(16), 30.0, tip, contrast=0.25)
    res = Localizer(on, mode=mode).localize(img, 30.0, entry_px=tip - 220.0 * d)
    assert res.detected and np.hypot(*(res.tip_px - tip)) * PIXEL_MM < 1.0


@pytest.mark.parametrize("mode", LOCALIZER_MODES)
def test_the_entry_option_leaves_long_needles_as_they_were(mode):
    tip = tip_for(40.0)
    img = frame(np.random.default_rng(3), 40.0, tip)
    entry = tip - 220.0 * axis_direction(40.0)
    a = Localizer(CFG, mode=mode).localize(img, 40.0, entry_px=entry)
    b = Localizer(replace(CFG, entry_min_length_mm=2.0), mode=mode).localize(img, 40.0,
                                                                            entry_px=entry)
    assert a.detected and b.detected
    np.testing.assert_array_equal(a.tip_px, b.tip_px)
    assert a.angle_deg == b.angle_deg


# ----------------------------------------------------------------------------- the prior path


def _run_state(loc, img, ref, prior):
    st = loc.start(img, ref, prior)
    for _, step in loc.steps():
        step(st)
    return st


def test_prior_band_follows_an_insertion_frame_by_frame():
    angle, loc = 32.0, Localizer(CFG, mode="fast")
    d = axis_direction(angle)
    entry = np.array([60.0, 40.0])
    prior = None
    for k, depth in enumerate((200.0, 230.0, 260.0, 290.0)):  # the needle advances
        tip = entry + depth * d
        img = frame(np.random.default_rng(300 + k), angle, tip, length_px=depth)
        st = _run_state(loc, img, angle, prior)
        res = loc.finish(st)
        assert res.detected, res.reason
        assert st.band == (prior is not None)  # stage 1 ran only in the prior's band
        assert np.linalg.norm(res.tip_px - tip) < 5.0  # 0.4 mm
        assert abs(res.angle_deg - angle) < 1.0
        if prior is not None:  # the same answer as the full-frame search
            full = loc.localize(img, angle)
            assert np.linalg.norm(res.tip_px - full.tip_px) < 2.0
        prior = res


def test_a_wrong_prior_falls_back_to_the_full_frame():
    loc = Localizer(CFG, mode="fast")
    angle, tip = 30.0, tip_for(30.0)
    img = frame(np.random.default_rng(21), angle, tip)
    good = loc.localize(img, angle)
    # the same angle, the axis 8 mm to the side: the band holds no needle
    shifted = replace(good, axis_point_px=good.axis_point_px + 100.0 * np.array([-0.5, 0.866]))
    # another needle's axis entirely (the reference disagrees): no band at all
    other = loc.localize(frame(np.random.default_rng(22), 150.0, tip_for(150.0)), 150.0)
    for wrong, banded in ((shifted, False), (other, False)):
        st = _run_state(loc, img, angle, wrong)
        res = loc.finish(st)
        assert res.detected, res.reason
        assert st.band is banded and np.linalg.norm(res.tip_px - tip) < 5.0  # 0.4 mm
    # without a reference the prior's angle replaces the orientation bank (fast mode): the
    # wrong prior's 150 deg finds no line along 30 deg, and says so; without the prior the
    # bank finds the needle, and faithful mode (which takes no prior) finds it regardless
    res = loc.localize(img, None, prior=other)
    assert not res.detected and res.tip_px is None and "min_length_mm" in res.reason
    for found in (loc.localize(img, None),
                  Localizer(CFG, mode="faithful").localize(img, None, prior=other)):
        assert found.detected, found.reason
        assert np.linalg.norm(found.tip_px - tip) < 5.0 and abs(found.angle_deg - angle) < 1.0
    # a needle-free frame stays needle-free whatever the prior
    empty = frame(np.random.default_rng(23), angle, None, needle=False)
    assert not loc.localize(empty, angle, prior=good).detected


def test_prior_path_threaded_equals_sequential():
    loc = Localizer(CFG, mode="fast")
    angles = (25.0, 140.0, 165.0)
    frames = [frame(np.random.default_rng(40 + i), a, tip_for(a)) for i, a in enumerate(angles)]
    priors = [loc.localize(f, a) for f, a in zip(frames, angles, strict=True)]
    nxt = [frame(np.random.default_rng(50 + i), a, tip_for(a)) for i, a in enumerate(angles)]
    expected = [loc.localize(f, a, prior=p) for f, a, p in zip(nxt, angles, priors, strict=True)]
    states = [loc.start(f, a, p) for f, a, p in zip(nxt, angles, priors, strict=True)]
    run_steps_in_threads(loc, states)
    for st, exp in zip(states, expected, strict=True):
        got = loc.finish(st)
        assert st.band and got.detected
        np.testing.assert_array_equal(got.tip_px, exp.tip_px)
        assert got.angle_deg == exp.angle_deg


def test_direct_gabor_equals_the_dft_convolution():
    img = np.random.default_rng(24).random((90, 130)).astype(np.float32) * 255
    for angle in (0.0, 33.0, 160.0):
        ker = gabor_kernel(LocalizerConfig(), angle, 0.16, 2.0)  # 13x13: OpenCV's DFT path
        ref = gabor_response(img, ker)
        np.testing.assert_allclose(gabor_response_direct(img, ker), ref, atol=1e-4 * ref.max())
