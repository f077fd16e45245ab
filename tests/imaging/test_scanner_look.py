"""The scanner display chain (imaging.scanner_look): pixel maps, levels, options, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.imaging.scanner_look import LookedFrame, ScannerLook, apply_look, random_look

RENDER_MM, DR_DB = 0.08, 70.0


def dot_frame(col: int, row: int, shape=(120, 160)) -> np.ndarray:
    img = np.full(shape, 60, np.uint8)
    img[row - 1:row + 2, col - 1:col + 2] = 250
    return img


def brightest(out: LookedFrame) -> np.ndarray:
    x, y, w, h = out.scan_rect
    crop = out.image[y:y + h, x:x + w].astype(float)
    r, c = np.nonzero(crop > 0.5 * (crop.max() + np.median(crop)))  # the dot's pixels
    return np.array([c.mean() + x, r.mean() + y], float)


def test_the_default_look_is_the_identity():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    out = apply_look([img], ScannerLook(), RENDER_MM, DR_DB, rng)
    assert np.abs(out.image.astype(int) - img).max() <= 1
    np.testing.assert_allclose(out.to_output(np.array([10.0, 20.0])), [10.0, 20.0], atol=1e-9)
    assert out.scan_rect == (0, 0, 80, 60) and out.angle(30.0) == 30.0


@pytest.mark.parametrize("mirror", [False, True])
@pytest.mark.parametrize("pixel_mm", [0.05, 0.08, 0.15])
def test_points_follow_resampling_mirroring_and_margins(mirror, pixel_mm):
    look = ScannerLook(pixel_mm=pixel_mm, mirror=mirror, margins_px=(30, 20, 40, 10))
    out = apply_look([dot_frame(50, 70)], look, RENDER_MM, DR_DB, np.random.default_rng(0))
    mapped = out.to_output(np.array([50.0, 70.0]))
    assert np.linalg.norm(brightest(out) - mapped) <= 0.5
    x, y, w, h = out.scan_rect
    assert (x, y) == (30, 20) and out.image.shape == (h + 30, w + 70)
    assert abs(w - round(160 * RENDER_MM / pixel_mm)) <= 1
    assert out.image[:, :30].max() == 0  # a margin without text is black


def test_mirroring_maps_angles_left_to_right():
    out = apply_look([dot_frame(50, 70)], ScannerLook(mirror=True), RENDER_MM, DR_DB,
                     np.random.default_rng(0))
    assert out.angle(30.0) == pytest.approx(150.0)
    assert out.angle(-20.0) == pytest.approx(200.0)


def test_gain_tgc_and_dynamic_range_move_the_grey_levels():
    img = np.full((100, 40), 100, np.uint8)
    rng = np.random.default_rng(0)
    brighter = apply_look([img], ScannerLook(gain_db=6.0), RENDER_MM, DR_DB, rng).image
    assert abs(int(brighter[50, 20]) - (100 + round(6.0 * 255 / DR_DB))) <= 1
    ramp = apply_look([img], ScannerLook(tgc_db=(0.0, 10.0)), RENDER_MM, DR_DB, rng).image
    assert ramp[0, 20] <= 101 and ramp[-1, 20] >= 100 + 10.0 * 255 / DR_DB - 1
    narrow = apply_look([img], ScannerLook(dynamic_range_db=35.0), RENDER_MM, DR_DB, rng).image
    assert abs(int(narrow[50, 20]) - round(127.5 + (100 - 127.5) * 2)) <= 1  # twice the contrast


def test_compounding_and_speckle_reduction_lower_the_speckle_variance():
    rng = np.random.default_rng(1)
    looks = [np.clip(rng.normal(100, 25, (80, 80)), 0, 255).astype(np.uint8) for _ in range(3)]
    one = apply_look(looks[:1], ScannerLook(), RENDER_MM, DR_DB, rng).image.std()
    three = apply_look(looks, ScannerLook(), RENDER_MM, DR_DB, rng).image.std()
    smooth = apply_look(looks[:1], ScannerLook(speckle_reduction=1.0), RENDER_MM, DR_DB,
                        rng).image.std()
    assert three < 0.7 * one and smooth < 0.8 * one


def test_shadow_darkens_only_its_band():
    img = np.full((50, 200), 120, np.uint8)
    look = ScannerLook(shadow_db=15.0, shadow_mm=(4.0, 8.0))  # columns 50..100 at 0.08 mm/px
    out = apply_look([img], look, RENDER_MM, DR_DB, np.random.default_rng(0)).image
    assert out[25, 75] < 120 - 14 * 255 / DR_DB and out[25, 10] == 120 and out[25, 190] == 120


def test_interface_elements_are_drawn_outside_the_scan_area_except_its_edges():
    look = ScannerLook(margins_px=(60, 60, 60, 20), text=True, ruler=True, sector_edges=True,
                       edge_grey=220)
    img = np.full((120, 160), 40, np.uint8)
    out = apply_look([img], look, RENDER_MM, DR_DB, np.random.default_rng(0))
    x, y, w, h = out.scan_rect
    assert out.image[:y].max() > 200  # text on top
    assert out.image[y:y + h, x + w + 1:].max() > 200  # ruler or grey bar on the right
    assert out.image[y, x + w // 2] == 220  # the probe line
    assert (out.image[y + 3:y + h - 3, x + 3:x + w - 3] == 40).all()  # the data is untouched


def test_noise_floor_lifts_black_data():
    img = np.zeros((60, 60), np.uint8)
    out = apply_look([img], ScannerLook(noise_grey=8.0), RENDER_MM, DR_DB,
                     np.random.default_rng(0)).image
    assert 0.5 < (out > 3).mean() < 1.0


def test_random_looks_are_seeded_and_in_range():
    a = [random_look(np.random.default_rng(k), shadow_x_mm=(5.0, 9.0)) for k in range(40)]
    b = [random_look(np.random.default_rng(k), shadow_x_mm=(5.0, 9.0)) for k in range(40)]
    assert a == b
    assert all(0.05 <= lk.pixel_mm <= 0.15 for lk in a)
    assert {lk.mirror for lk in a} == {False, True}
    assert any(lk.shadow_db > 0 for lk in a) and any(lk.margins_px[0] > 0 for lk in a)
    assert all(5.0 <= lk.shadow_mm[0] <= 9.0 for lk in a if lk.shadow_db > 0)


@pytest.mark.parametrize("frames", [[], [np.zeros((4, 4), np.uint8), np.zeros((5, 4), np.uint8)],
                                    [np.zeros((4, 4, 3), np.uint8)]])
def test_bad_frames_raise(frames):
    with pytest.raises(ValueError, match="frames"):
        apply_look(frames, ScannerLook(), RENDER_MM, DR_DB, np.random.default_rng(0))


@pytest.mark.parametrize("mirror", [False, True])
def test_flipping_maps_points_and_angles_up_to_down(mirror):
    look = ScannerLook(flip=True, mirror=mirror, margins_px=(10, 20, 30, 40))
    out = apply_look([dot_frame(50, 30)], look, RENDER_MM, DR_DB, np.random.default_rng(0))
    assert np.linalg.norm(brightest(out) - out.to_output(np.array([50.0, 30.0]))) <= 0.5
    assert out.to_output(np.array([50.0, 30.0]))[1] == pytest.approx(20 + 119 - 30)
    assert out.angle(30.0) == pytest.approx(210.0 if mirror else 330.0)  # a rotation by 180


def test_a_fan_blacks_out_what_lies_outside_the_sector():
    from needle_gym.imaging.scanner_look import fan_mask

    img = np.full((240, 320), 120, np.uint8)
    look = ScannerLook(fan_deg=60.0, margins_px=(5, 5, 5, 5), sector_edges=True, edge_grey=220)
    out = apply_look([img], look, RENDER_MM, DR_DB, np.random.default_rng(0))
    fan = fan_mask(320, 240, 60.0)
    assert out.fan is not None and out.fan[5:245, 5:325].sum() == fan.sum()
    data = out.image[5:245, 5:325]
    assert data[fan == 0].max() == 0  # black outside, the outline inside the sector
    assert data[5, 5] == 0 and data[120, 160] == 120  # a top corner; the middle
    widths = fan.sum(axis=1)
    assert widths[30] < widths[180]  # narrow at the probe (the top), wide at depth
    assert out.in_data(np.array([165.0, 125.0]), 3.0)
    assert not out.in_data(np.array([10.0, 10.0]))
    flipped = apply_look([img], ScannerLook(fan_deg=60.0, flip=True), RENDER_MM, DR_DB,
                         np.random.default_rng(0))
    np.testing.assert_array_equal(flipped.fan, fan[::-1])
