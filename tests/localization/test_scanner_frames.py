"""The localizer's tip change point, flipped frames, curved-probe fans and a water tank's bead
(issue 16).

Frames are the renderer's, some through the scanner display chain, with the renderer's truth;
the real phantom frames are never used here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from needle_gym.config import load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.imaging.scanner_look import ScannerLook, apply_look
from needle_gym.localization import Localizer
from needle_gym.localization.shaft import step_end
from needle_gym.paper.scanner_look_accuracy import make_look_case, render_look_case
from needle_gym.paper.tip_sweep import tip_bias_sweep


@pytest.mark.parametrize("blur", [0.5, 2.0, 6.0])
@pytest.mark.parametrize("level", [0.2, 1.0, 5.0])
def test_the_step_fit_puts_a_blurred_end_at_its_true_column(blur, level):
    u = np.arange(200, dtype=float)
    profile = gaussian_filter1d(np.where(u <= 120.0, level, 0.02 * level), blur, mode="nearest")
    assert step_end(profile, 124, 30) == pytest.approx(120.5, abs=0.3)


def test_the_step_fit_without_a_step_keeps_the_centre():
    assert step_end(np.ones(50), 20, 10) == 20.0
    assert step_end(np.arange(50.0), 20, 10) == 20.0  # rising: the shaft is never above


def test_the_default_tip_is_unbiased_across_probe_settings_and_pixel_sizes():
    """Frequency, pulse length, a narrow beam and pixel sizes 0.05-0.12 mm/px: the step fit's
    median signed error along the axis within 0.1 mm, where the fixed 35 % level drifts."""
    out = tip_bias_sweep(3, seed=0, progress=False)
    for name, by_rule in out.items():
        step = by_rule["step@0.5"]
        assert step["detected"] == 3, name
        if name.startswith(("wide_beam", "5MHz")):  # a bright tip echo blurred by a wide beam
            assert step["along_median_mm"] < 0.8, name
        else:
            assert abs(step["along_median_mm"]) < 0.1, name


def render(medium: str, entry_mm, angle_deg: float, length_mm: float, seed: int = 0):
    cfg = load_config(medium=medium)
    d = axis_direction(angle_deg)
    base = np.asarray(entry_mm, float)
    shaft = ShaftGeometry(np.r_[base, 0.0], np.r_[base + length_mm * d, 0.0],
                          cfg.needle.diameter_mm)
    img, truth = UltrasoundRenderer(cfg, np.random.default_rng(seed)).render(shaft=shaft)
    return img, truth, cfg


def looked(img, truth, cfg, look):
    out = apply_look([img], look, cfg.geometry.pixel_mm, cfg.ultrasound.dynamic_range_db,
                     np.random.default_rng(1))
    return out, (None if truth is None else out.to_output(truth.visible_tip_px))


FAN = dict(fan_deg=70.0, margins_px=(40, 50, 40, 20), sector_edges=True, edge_grey=230,
           text=True)


@pytest.mark.parametrize("flip", [False, True])
@pytest.mark.parametrize("given_angle", [True, False])
def test_a_needle_in_a_sector_fan_is_found_and_the_fan_tells_the_probe_side(flip, given_angle):
    img, truth, cfg = render("gelatin", (14.0, 6.0), 30.0, 20.0, seed=3)
    out, tip = looked(img, truth, cfg, ScannerLook(pixel_mm=0.09, flip=flip, **FAN))
    res = Localizer(pixel_mm=0.09).localize(out.image, out.angle(30.0) if given_angle else None)
    assert res.scan_area.region is not None and res.scan_area.probe_bottom == flip
    assert res.detected and np.linalg.norm(res.tip_px - tip) * 0.09 < 0.5
    assert abs((res.angle_deg - out.angle(30.0) + 180.0) % 360.0 - 180.0) < 1.0


@pytest.mark.parametrize("medium", ["gelatin", "water"])
def test_a_sector_fans_edges_are_no_needle(medium):
    cfg = load_config(medium=medium)
    img, _ = UltrasoundRenderer(cfg, np.random.default_rng(4)).render(shaft=None)
    for flip in (False, True):
        out, _ = looked(img, None, cfg, ScannerLook(pixel_mm=0.08, flip=flip, **FAN))
        loc = Localizer(pixel_mm=0.08)
        assert not loc.localize(out.image).detected
        assert not loc.localize(out.image, out.angle(35.0)).detected


@pytest.mark.parametrize("mode", ["fast", "faithful"])
def test_a_flipped_frame_with_the_probe_side_given_keeps_the_tip(mode):
    img, truth, cfg = render("agar", (4.0, 3.0), 25.0, 25.0, seed=5)
    out, tip = looked(img, truth, cfg, ScannerLook(flip=True, margins_px=(0, 0, 0, 0)))
    assert out.angle(25.0) == pytest.approx(335.0)
    res = Localizer(mode=mode, probe_side="bottom").localize(out.image, out.angle(25.0))
    assert res.detected and np.linalg.norm(res.tip_px - tip) * 0.08 < 0.3
    upright = Localizer(mode=mode).localize(img, 25.0)
    # the wall offset goes toward the bottom of the flipped frame (away from its probe)
    flipped_back = np.array([res.tip_px[0], img.shape[0] - 1 - res.tip_px[1]])
    assert np.linalg.norm(flipped_back - upright.tip_px) < 1.5


# scanner-look cases (seed 0) of flipped linear frames whose comet tail lies above the shaft:
# measured on the upper side, as for an upright frame, their contrast was 2.4-3.9 < 4 (missed)
FLIPPED_TAIL_CASES = (12, 93, 252, 450)


@pytest.mark.parametrize("i", FLIPPED_TAIL_CASES)
def test_a_flipped_frame_s_needle_is_found_with_nothing_given(i):
    out, tip = render_look_case(make_look_case(i, 0))
    assert out.flip and out.fan is None and tip is not None
    res = Localizer(mode="fast", pixel_mm=out.pixel_mm).localize(out.image)
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) * out.pixel_mm < 1.0  # the wall offset: ~0.7 mm
    assert abs((res.angle_deg - out.angle(make_look_case(i, 0)["angle_deg"]) + 180.0) % 360.0
               - 180.0) < 1.0  # fmt: skip


def test_a_bad_probe_side_is_refused():
    with pytest.raises(ValueError, match="probe_side"):
        Localizer(probe_side="left")


def test_a_speckle_chain_across_a_water_tanks_bead_is_no_needle():
    """The scanner-look case that was a false positive: a flipped fan over a water tank whose
    bead's speckle RANSAC strung into a line (contrast 8.8 against the bead's own speckle)."""
    case = make_look_case(429, 0)
    assert case["medium"] == "water" and case["kind"] == "none"
    out, _ = render_look_case(case)
    loc = Localizer(pixel_mm=out.pixel_mm, probe_side="bottom" if out.flip else "top")
    res = loc.localize(out.image, out.angle(case["angle_deg"]))
    assert not res.detected and "bright region" in res.reason


@pytest.mark.parametrize("seed", [0, 1])
def test_a_needle_in_a_water_tank_beside_the_bead_is_still_found(seed):
    img, truth, cfg = render("water", (4.0, 3.0), 25.0, 22.0, seed=seed)
    res = Localizer().localize(img, 25.0)
    assert res.detected and np.linalg.norm(res.tip_px - truth.visible_tip_px) * 0.08 < 0.5


def test_a_dark_mediums_bright_echoes_are_no_fan_outline():
    """A water-ethanol frame whose needle echoes and bead make a large bright blob: the scan
    area stays the whole frame (the blob is no sector's outline) and the needle is found."""
    from needle_gym.paper.localizer_accuracy import make_case, render_case

    case = make_case(80, 0)
    assert case["medium"] == "water_ethanol" and case["kind"] == "in_plane"
    img, truth, pixel_mm = render_case(case)
    res = Localizer(pixel_mm=pixel_mm).localize(img, case["angle_deg"])
    assert res.scan_area.source == "frame" and res.detected
    assert np.linalg.norm(res.tip_px - truth.visible_tip_px) * pixel_mm < 0.5


@pytest.mark.parametrize("i", [257, 530])  # a linear frame without margins; a fan with text
def test_a_dark_mediums_sparse_scatterers_are_data_not_only_the_needles_echo_band(i, monkeypatch):
    """A water-ethanol scanner-look frame: few of its cells are mostly bright, and the largest
    region of those is the needle's band of reverberation copies or a block of text. Its sparse
    scatterers tell a dark medium, whose scan area is found as a black medium's (the whole
    frame, or the fan's outline), so the tip lies inside it."""
    from needle_gym.localization import scan_area

    case = make_look_case(i, 0)
    assert case["medium"] == "water_ethanol" and case["kind"] == "in_plane"
    out, tip = render_look_case(case)
    loc = Localizer(mode="fast", pixel_mm=out.pixel_mm)
    res = loc.localize(out.image, out.angle(case["angle_deg"]))
    assert res.scan_area.contains(tip) and res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) * out.pixel_mm < 0.5
    monkeypatch.setattr(scan_area, "SPARSE_GAIN", np.inf)  # mostly-bright cells only
    res = loc.localize(out.image, out.angle(case["angle_deg"]))
    assert not res.scan_area.contains(tip) and not res.detected
