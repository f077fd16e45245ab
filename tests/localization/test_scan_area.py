"""The localizer on scanner-like frames: scan area, whole shafts, any direction (issue 16).

Frames are the renderer's, through the scanner display chain, with the renderer's truth; the
real phantom frames are never used here.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import UltrasoundRenderer
from needle_gym.imaging.scanner_look import ScannerLook, apply_look
from needle_gym.localization import Localizer
from needle_gym.localization.scan_area import find_scan_area, given_area, parse_roi
from needle_gym.localization.shaft import entry_end, extend_run

SPECKLE_RECT = (70, 50, 400, 300)  # x, y, w, h


def speckle_in_margins(rng: np.random.Generator, text: bool = True) -> np.ndarray:
    """Smoothed Rayleigh speckle in SPECKLE_RECT of a black 480x560 frame, a bright probe line
    on its top edge, and interface text, a grey bar and ruler ticks in the margins."""
    img = np.zeros((480, 560), np.uint8)
    x, y, w, h = SPECKLE_RECT
    speck = np.abs(rng.normal(size=(h, w)) + 1j * rng.normal(size=(h, w))).astype(np.float32)
    img[y:y + h, x:x + w] = np.clip(60 * cv2.GaussianBlur(speck, (0, 0), 1.0), 5, 255)
    img[y:y + 3, x:x + w] = 230
    if text:
        for i in range(3):
            cv2.putText(img, "LOGIQ 11L Gn 48 DR 66", (5, 14 + 14 * i), cv2.FONT_HERSHEY_SIMPLEX,
                        0.45, 255, 1)
        img[80:300, x + w + 30:x + w + 40] = np.linspace(255, 0, 220).astype(np.uint8)[:, None]
        for r in range(y, y + h, 12):
            cv2.line(img, (x + w + 5, r), (x + w + 12, r), 220, 1)
    return img


def test_scan_area_excludes_margins_text_bar_and_probe_line():
    area = find_scan_area(speckle_in_margins(np.random.default_rng(0)), 0.08, 10)
    x, y, w, h = SPECKLE_RECT
    assert area.source == "found" and all(area.margins)
    np.testing.assert_allclose(area.rect, SPECKLE_RECT, atol=4)
    ix, iy, iw, ih = area.inner
    assert iy >= y + 3 + 10 and ix >= x + 10 and ix + iw <= x + w - 10  # past the line, shrunk
    assert not area.contains(np.array([x + 2.0, y + 100.0]))
    assert area.contains(np.array([x + w / 2.0, y + h / 2.0]))


@pytest.mark.parametrize("img", [np.zeros((200, 300), np.uint8),
                                 np.full((200, 300), 90, np.uint8)])
def test_frames_without_margins_or_data_are_the_whole_frame(img):
    area = find_scan_area(img, 0.08, 10)
    assert area.rect == area.inner == (0, 0, 300, 200) and not any(area.margins)


def test_roi_strings_are_parsed_or_refused():
    assert parse_roi(" 10, 20,300,200") == (10, 20, 300, 200)
    for bad in ("1,2,3", "a,b,c,d", "1,2,3,4,5", "-1,0,10,10", "0,0,0,10"):
        with pytest.raises(ValueError, match="roi"):
            parse_roi(bad)
    with pytest.raises(ValueError, match="no usable part"):
        given_area((900, 900, 50, 50), (480, 640), 10)


def test_extend_run_bridges_gaps_to_returning_segments_only():
    vals = np.r_[np.full(10, 9.0), np.zeros(5), np.full(6, 9.0), np.zeros(3), np.full(2, 9.0)]
    kw = {"threshold": 5.0, "start": 9, "bridge": 1, "max_gap": 6, "min_segment": 4,
          "min_level": 6.0}
    assert extend_run(vals, **kw) == 20  # past the 5-sample gap; the 2-sample blob is speckle
    assert extend_run(vals, **{**kw, "max_gap": 4}) == 9  # the gap is too long
    assert extend_run(vals, **{**kw, "min_level": 10.0}) == 9  # the segment is too dim
    assert extend_run(vals, **{**kw, "start": 3}) == 3  # the run's own samples do not extend it


def test_entry_end_needs_one_end_near_the_edge_and_the_other_far():
    assert entry_end(1.0, 40.0, 3.0, 1.0) == 0 and entry_end(40.0, 2.0, 3.0, 1.0) == 1
    assert entry_end(1.0, 2.9, 3.0, 1.0) == -1 and entry_end(20.0, 30.0, 3.0, 1.0) == -1
    assert entry_end(0.1, 2.5, 3.0, 1.0) == -1  # the floor: both ends near the edge


def render(medium: str, entry_mm, angle_deg: float, length_mm: float, seed: int = 0):
    cfg = load_config(medium=medium)
    d = axis_direction(angle_deg)
    base = np.asarray(entry_mm, float)
    tip = base + length_mm * d
    shaft = ShaftGeometry(np.r_[base, 0.0], np.r_[tip, 0.0], cfg.needle.diameter_mm)
    img, truth = UltrasoundRenderer(cfg, np.random.default_rng(seed)).render(shaft=shaft)
    return img, truth, cfg


def looked(img, truth, cfg, look):
    out = apply_look([img], look, cfg.geometry.pixel_mm, cfg.ultrasound.dynamic_range_db,
                     np.random.default_rng(1))
    return out, out.to_output(truth.visible_tip_px)


SCANNER = ScannerLook(pixel_mm=0.11, mirror=True, margins_px=(60, 70, 50, 30), text=True,
                      ruler=True, sector_edges=True, edge_grey=230, gain_db=4.0,
                      dynamic_range_db=55.0, noise_grey=6.0)


@pytest.mark.parametrize("medium", ["water", "gelatin", "agar"])
@pytest.mark.parametrize("given_angle", [True, False])
def test_needle_in_a_scanner_frame_is_found_inside_its_scan_area(medium, given_angle):
    img, truth, cfg = render(medium, (4.0, 3.0), 25.0, 30.0)
    out, tip = looked(img, truth, cfg, SCANNER)
    loc = Localizer(pixel_mm=out.pixel_mm)
    res = loc.localize(out.image, out.angle(25.0) if given_angle else None)
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) * out.pixel_mm < 0.5
    assert abs((res.angle_deg - out.angle(25.0) + 180.0) % 360.0 - 180.0) < 1.0  # direction too


def test_a_needle_going_up_from_the_side_is_found_without_an_angle():
    img, truth, cfg = render("gelatin", (0.3, 30.0), -30.0, 28.0)
    res = Localizer(pixel_mm=0.08).localize(img)
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - truth.visible_tip_px) * 0.08 < 0.5
    assert abs((res.angle_deg + 30.0 + 180.0) % 360.0 - 180.0) < 1.0


def test_the_tip_is_found_past_a_shadow_across_the_shaft():
    img, truth, cfg = render("gelatin", (4.0, 3.0), 20.0, 36.0)
    xs = 4.0 + np.array([0.45, 0.6]) * 36.0 * np.cos(np.deg2rad(20.0))
    look = ScannerLook(shadow_db=22.0, shadow_mm=(float(xs[0]), float(xs[1])))
    out, tip = looked(img, truth, cfg, look)
    res = Localizer(pixel_mm=0.08).localize(out.image, 20.0)
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) * 0.08 < 0.5


def test_a_given_roi_that_misses_the_needle_reports_no_needle_inside_it():
    img, truth, cfg = render("gelatin", (4.0, 3.0), 25.0, 30.0)
    loc = Localizer(pixel_mm=0.08, scan_rect=(400, 300, 240, 180))  # below and right of the tip
    res = loc.localize(img, 25.0)
    assert not res.detected and res.reason
    with pytest.raises(ValueError, match="scan_rect"):
        Localizer(scan_rect=(0, 0, -5, 10))
    res = Localizer(scan_rect=(2000, 2000, 10, 10)).localize(img, 25.0)
    assert not res.detected and "no usable part" in res.reason


def test_grey_per_db_is_read_from_the_speckle():
    from needle_gym.localization.shaft import FALLBACK_GREY_PER_DB, grey_per_db

    rng = np.random.default_rng(3)
    amp = np.abs(rng.normal(size=(300, 300)) + 1j * rng.normal(size=(300, 300)))
    for gain in (2.0, 4.0):  # grey levels per dB
        img = np.clip(120 + gain * 20 * np.log10(amp), 0, 255).astype(np.float32)
        assert grey_per_db(img, (0, 0, 300, 300)) == pytest.approx(gain, rel=0.08)
    black = np.zeros((300, 300), np.float32)
    assert grey_per_db(black, (0, 0, 300, 300)) == FALLBACK_GREY_PER_DB


def test_linear_profile_puts_half_amplitude_where_a_blurred_step_ends():
    from needle_gym.localization.ops import level_crossing
    from needle_gym.localization.shaft import linear_profile

    u = np.arange(200, dtype=float)
    amp = 0.02 + 0.5 * (1 - np.tanh((u - 120.0) / 4.0))  # a blurred end at column 120
    grey = 3.0 * 20 * np.log10(amp) + 150  # 3 grey per dB
    lin = linear_profile(grey, 3.0, 0)
    assert level_crossing(lin, 121, 30, 0.5) == pytest.approx(120.0, abs=0.5)


@pytest.mark.parametrize("mode", ["fast", "faithful"])
def test_the_amplitude_tip_profile_finds_a_rendered_tip(mode):
    from needle_gym.config import LocalizerConfig

    img, truth, cfg = render("gelatin", (4.0, 3.0), 30.0, 25.0, seed=2)
    loc = Localizer(LocalizerConfig(tip_profile="amplitude", tip_level=0.5), mode=mode)
    res = loc.localize(img, 30.0)
    assert res.detected and np.linalg.norm(res.tip_px - truth.visible_tip_px) * 0.08 < 0.4


def test_without_an_angle_a_vertical_bar_is_no_needle_but_with_one_it_is_a_line():
    rng = np.random.default_rng(5)
    speck = np.abs(rng.normal(size=(480, 640)) + 1j * rng.normal(size=(480, 640)))
    img = np.clip(60 * cv2.GaussianBlur(speck.astype(np.float32), (0, 0), 1.0), 0, 255)
    img[100:400, 400:404] = 250  # a vertical bright bar, as a grey bar or a sector edge
    img = img.astype(np.uint8)
    res = Localizer().localize(img)
    assert not res.detected and "max_steepness_deg" in res.reason
    assert Localizer().localize(img, 90.0).detected  # a planned angle may be vertical


def test_a_speckle_bead_in_a_noisy_water_frame_is_no_needle():
    # the water tank's bead (a speckle disk) on a visible noise floor: against the dark, a chain
    # of its speckle has a high contrast; against the speckle beside it, it does not
    cfg = load_config(medium="water")
    img, _ = UltrasoundRenderer(cfg, np.random.default_rng(4)).render(shaft=None)
    look = ScannerLook(pixel_mm=0.09, noise_grey=4.0, dynamic_range_db=47.0, margins_px=(60,) * 4)
    out = apply_look([img], look, 0.08, cfg.ultrasound.dynamic_range_db, np.random.default_rng(1))
    for angle in (20.0, 35.0, 150.0):
        res = Localizer(pixel_mm=0.09).localize(out.image, angle)
        assert not res.detected, (angle, res.tip_px)


def test_a_scan_area_fills_its_box_and_a_needles_echo_band_does_not():
    from needle_gym.imaging.scanner_look import FAN_DEG, fan_mask
    from needle_gym.localization.scan_area import _fills_its_box, _regions

    rect = np.zeros((120, 160), np.uint8)
    rect[10:110, 20:150] = 1
    assert _fills_its_box(_regions(rect))
    for deg in FAN_DEG:  # the widest and the narrowest sector the scanner look draws
        assert _fills_its_box(_regions(fan_mask(160, 120, deg)))
    band = np.zeros((120, 160), np.uint8)  # 14 cells thick, along a 30 deg diagonal
    cv2.line(band, (10, 10), (150, 90), 1, thickness=14)
    assert not _fills_its_box(_regions(band))
    assert not _fills_its_box(_regions(np.zeros((120, 160), np.uint8)))
