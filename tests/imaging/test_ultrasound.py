"""B-mode renderer: speckle statistics, PSF, needle artifacts, out-of-plane truth, goldens."""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.geometry import ArcPath, ShaftGeometry, axis_direction
from needle_gym.imaging import needle_echo as nd
from needle_gym.imaging.field import FWHM_PER_SIGMA, lateral_fwhm_mm
from needle_gym.imaging.renderer import UltrasoundRenderer, elevation_weight, needle_echo_amplitude
from needle_gym.validation import ultrasound as uc

DATA = Path(__file__).resolve().parents[1] / "data"
SMALL = {"image_width_px": 160, "image_height_px": 120}  # 12.8 x 9.6 mm


def _small(medium: str = "gelatin", **us) -> object:
    return load_config(medium=medium, geometry=SMALL, ultrasound=us)


def test_speckle_is_fully_developed_rayleigh():
    assert 1.81 <= uc.speckle_snr() <= 2.01


def test_psf_widths_match_pulse_and_beam_at_focus_and_off_focus():
    ax, lat = uc.psf_fwhm_rel_err()
    assert ax <= 0.10 and lat <= 0.10


def test_higher_frequency_gives_finer_point_response():
    widths = []
    for f in (5.0, 12.0):
        cfg = load_config(ultrasound={"center_frequency_mhz": f})
        rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
        env = rend.envelope(np.array([[24.0, 20.0]]), amplitudes=np.ones(1))
        widths.append(int((env[250] > env.max() / 2).sum()))
    assert widths[1] < widths[0]


def test_needle_cnr_falls_with_elevation_offset_and_vanishes_beyond_slice():
    curve = uc.cnr_vs_offset(n=9)
    cnrs = [c for _, c in curve]
    assert cnrs[0] > 2.0
    # non-increasing; 0.02 allows the speckle interference of an echo far below the speckle
    assert all(b <= a + 0.02 for a, b in zip(cnrs, cnrs[1:], strict=False))
    beyond = uc.needle_cnr(load_config(), (2.0 * load_config().ultrasound.slice_thickness_mm,))
    assert beyond[0] < 0.5


def test_water_needle_is_brightest_and_every_medium_shows_the_needle():
    by = uc.needle_cnr_by_medium()
    assert by["water"] == max(by.values())
    assert min(by.values()) > 1.0


def test_steeper_insertion_is_dimmer():
    us = load_config().ultrasound
    assert needle_echo_amplitude(us, 10.0) > needle_echo_amplitude(us, 30.0) > \
        needle_echo_amplitude(us, 60.0)
    steep, shallow = (uc.needle_cnr(load_config(geometry={"insertion_angle_deg": a}))[0]
                      for a in (50.0, 20.0))
    assert shallow > steep


def test_reverberation_spacing_is_the_needle_diameter():
    assert uc.reverb_spacing_rel_err() <= 0.15
    thick = load_config(medium="water", needle={"diameter_mm": 1.2})
    assert abs(uc.reverb_spacing_mm(thick) / 1.2 - 1.0) <= 0.15


def test_shadow_darkens_tissue_beneath_the_shaft():
    cfg = load_config(ultrasound={"reverb_count_n": 0, "shadow_db": 10.0})
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    shaft = uc.straight_shaft(cfg)
    plain, _ = rend.render()
    shaded, _ = rend.render(None, shaft)
    below = np.zeros(rend.shape, bool)
    below[300:400, 100:200] = True  # under the 30 deg shaft (x 8-16 mm, y 24-32 mm)
    diff_db = (plain[below].mean() - shaded[below].mean()) / rend.grey_per_db
    assert 7.0 < diff_db < 13.0


def _random_shadow(rng: np.random.Generator) -> tuple[nd.Shadow | None, tuple[int, int]]:
    us = load_config(ultrasound={"shadow_db": float(rng.uniform(1.0, 40.0))}).ultrasound
    shape = (int(rng.integers(40, 300)), int(rng.integers(40, 400)))
    px = 0.08
    base = np.array([rng.uniform(-5, shape[1] * px + 5), rng.uniform(-5, shape[0] * px),
                     rng.normal(0.0, 1.0)])
    a = math.radians(rng.uniform(-89.9, 89.9))  # down to nearly vertical: ramps of 1000s of px
    d = np.array([math.cos(a), math.sin(a), rng.normal(0.0, 0.05)])
    shaft = ShaftGeometry(base, base + rng.uniform(0.0, 40.0) * d, 0.7)
    return nd.shadow_of(us, shape, px, shaft, 255.0 / 70.0), shape


@pytest.mark.slow
def test_shadow_drawing_equals_its_per_pixel_definition():
    # draw() builds the map from a polygon and a band; it must match fade_at at every pixel
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        shadow, shape = _random_shadow(rng)
        if shadow is None:
            continue
        frame = rng.integers(0, 256, shape, dtype=np.uint8)
        rows = np.arange(shadow.r0, shape[0], dtype=np.float32)[:, None]
        want = frame.astype(int)
        want[shadow.r0:, shadow.c0:shadow.c1] -= shadow.fade_at(rows, slice(None)).astype(int)
        shadow.draw(frame)
        np.testing.assert_array_equal(frame, np.maximum(want, 0))
        checked += 1
    assert checked > 250


def test_speckle_moves_with_the_tissue():
    assert uc.speckle_shift_ncc() >= 0.9


def test_whole_pixel_shift_moves_the_frame_exactly_with_the_tissue():
    cfg = _small()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(3))
    old, _ = rend.render()
    new, _ = rend.render(rend.scatterers_rest_mm + np.array([0.0, 8 * cfg.geometry.pixel_mm]))
    a, b = new[20:-20, 20:-20].astype(float), old[12:-28, 20:-20].astype(float)
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.98


def test_same_seed_same_frame_bit_for_bit():
    assert uc.is_deterministic()
    other = UltrasoundRenderer(_small(), np.random.default_rng(8)).render()[0]
    assert not np.array_equal(other, UltrasoundRenderer(_small(), np.random.default_rng(7))
                              .render()[0])


@pytest.mark.parametrize("target", [(6.0, 5.0), (6.0, 0.5), (1.0, 9.4)])
def test_lesion_scales_exactly_the_scatterers_within_its_radius(target):
    # the same seed draws the same speckle; the lesion (tested only near its rows) changes the
    # amplitudes of the scatterers within its radius of the target and no others
    geom = {**SMALL, "target_mm": list(target)}
    plain = UltrasoundRenderer(load_config(medium="gelatin", geometry=geom,
                                           ultrasound={"lesion_radius_mm": 0.0}),
                               np.random.default_rng(3))
    cfg = load_config(medium="gelatin", geometry=geom,
                      ultrasound={"lesion_radius_mm": 2.0, "lesion_echogenicity_db": -6.0})
    lesion = UltrasoundRenderer(cfg, np.random.default_rng(3))
    np.testing.assert_array_equal(lesion.scatterers_rest_mm, plain.scatterers_rest_mm)
    pos = plain.scatterers_rest_mm
    inside = np.hypot(pos[:, 0] - target[0], pos[:, 1] - target[1]) <= 2.0
    assert inside.sum() > 20
    ratio = lesion.amplitudes / plain.amplitudes
    np.testing.assert_allclose(ratio[inside], 10.0 ** (-6.0 / 20.0), rtol=1e-12)
    np.testing.assert_array_equal(ratio[~inside], 1.0)


def test_truth_in_plane_tip_is_visible():
    cfg = load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    shaft = uc.straight_shaft(cfg)
    _, truth = rend.render(None, shaft)
    assert truth.tip_visible and truth.needle_visible and not truth.misaligned
    np.testing.assert_allclose(truth.visible_tip_mm, shaft.tip_mm[:2])
    np.testing.assert_allclose(truth.true_tip_px, shaft.tip_mm[:2] / cfg.geometry.pixel_mm)


def _visibility_by_the_array_helpers(rend: UltrasoundRenderer, shaft: ShaftGeometry):
    """The visibility half-thickness through the array helpers the renderer's float path
    restates (the beam angle, the beam width at the shaft's mean depth)."""
    from needle_gym.imaging.field import lateral_fwhm_mm
    from needle_gym.imaging.renderer import FWHM_PER_SIGMA

    us = rend.us
    thr, k, cut, _ = rend._visibility_constants()
    a = math.radians(nd.beam_shaft_deg(shaft))
    depth = float((shaft.base_mm[1] + shaft.tip_mm[1]) / 2.0)
    sx = float(lateral_fwhm_mm(us, max(depth, 0.0))) / FWHM_PER_SIGMA / rend.px_mm
    sy = rend.sigma_ax_px
    tilt = 1.0 / math.sqrt((math.cos(a) / sx) ** 2 + (math.sin(a) / sy) ** 2) / sx
    ratio = thr / (needle_echo_amplitude(us, math.degrees(a)) * tilt)
    if ratio >= 1.0:
        return None
    return min(cut, us.slice_thickness_mm * math.sqrt(math.log(1.0 / ratio) / k))


def test_visibility_on_floats_is_the_array_helpers_bit_for_bit():
    cfg = load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    rng = np.random.default_rng(4)
    for _ in range(100):
        base = np.array([*rng.uniform(0.0, 30.0, 2), 0.0])
        tip = base + np.array([*rng.uniform(-30.0, 30.0, 2), 0.0])
        shaft = ShaftGeometry(base, tip, 0.7)
        assert rend.visibility_half_thickness_mm(shaft) == _visibility_by_the_array_helpers(
            rend, shaft)  # fmt: skip
    point = np.array([5.0, 5.0, 0.0])
    still = ShaftGeometry(point, point.copy(), 0.7)  # no length: the beam angle is 90 deg
    assert rend.visibility_half_thickness_mm(still) == _visibility_by_the_array_helpers(rend, still)


@pytest.mark.parametrize("bent", [False, True])
def test_truth_clips_a_shaft_leaving_the_image_at_its_border(bent):
    """A shaft that runs out of the frame is visible up to the border, its tip not."""
    cfg = load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    hi_x = (cfg.geometry.image_width_px - 1) * cfg.geometry.pixel_mm
    base = np.array([hi_x - 8.0, 10.0])
    path = ArcPath(base, axis_direction(20.0), 1.0 / 150.0 if bent else 0.0)
    s = np.linspace(0.0, 16.0, 9)
    v = np.column_stack([path.point(s), np.zeros(len(s))])
    shaft = ShaftGeometry(v[0], v[-1], 0.7, v[1:-1] if bent else None)
    truth = rend.truth(shaft)
    assert truth.needle_visible and not truth.tip_visible and not truth.misaligned
    np.testing.assert_allclose(truth.visible_segment_mm[0], base, atol=1e-9)
    assert truth.visible_tip_mm[0] == pytest.approx(hi_x, abs=1e-9)  # on the border
    inside = ShaftGeometry(v[0], v[4], 0.7, v[1:4] if bent else None)  # half: in the frame
    whole = rend.truth(inside)
    assert whole.tip_visible
    np.testing.assert_allclose(whole.visible_tip_mm, v[4, :2], atol=1e-9)


def test_truth_misaligned_shows_the_crossing_segment():
    cfg = load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    shaft = uc.straight_shaft(cfg, offset_mm=-3.0, tilt_deg=15.0)  # crosses z=0 at 56 %
    frame, truth = rend.render(None, shaft)
    crossing = shaft.plane_crossing_mm()
    assert truth.misaligned and truth.needle_visible and not truth.tip_visible
    seg = truth.visible_segment_mm
    # the visible part straddles the crossing and ends before the true tip
    along = [(p - shaft.base_mm[:2]) @ shaft.in_plane_direction() for p in (*seg, crossing[:2])]
    assert along[0] < along[2] < along[1] < shaft.length_mm
    # and the frame agrees: bright at the crossing, dark on the shaft near the true tip
    px = cfg.geometry.pixel_mm
    near_tip = shaft.point_at(0.97)[:2]
    at = [int(round(v / px)) for v in crossing[:2] + nd.up_normal(shaft) * 0.36]
    tip_px = [int(round(v / px)) for v in near_tip + nd.up_normal(shaft) * 0.36]
    assert frame[at[1], at[0]] > frame[tip_px[1], tip_px[0]] + 40


def test_needle_far_out_of_plane_vanishes():
    cfg = load_config()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    plain, _ = rend.render()
    frame, truth = rend.render(None, uc.straight_shaft(cfg, offset_mm=4.0))
    assert not truth.needle_visible and truth.visible_tip_mm is None and truth.misaligned
    np.testing.assert_array_equal(frame, plain)


def test_elevation_profile_halves_at_half_the_slice_thickness():
    us = load_config().ultrasound
    assert math.isclose(float(elevation_weight(us, us.slice_thickness_mm / 2)), 0.5)


@pytest.mark.parametrize("key,value", [("center_frequency_mhz", 0.1), ("slice_thickness_mm", -1),
                                       ("dynamic_range_db", 500.0), ("reverb_count_n", 1.5)])
def test_out_of_range_config_names_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        load_config(ultrasound={key: value})


def test_nan_state_is_rejected():
    rend = UltrasoundRenderer(_small(), np.random.default_rng(0))
    pos = rend.scatterers_rest_mm.copy()
    pos[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        rend.render(pos)
    with pytest.raises(ValueError, match="shape"):
        rend.render(pos[:10])
    bad = ShaftGeometry(np.array([4.0, 4.0, 0.0]), np.array([np.nan, 8.0, 0.0]), 0.7)
    with pytest.raises(ValueError, match="finite"):
        rend.render(None, bad)


# ----------------------------------------------------------------------------- fast path
# A frame re-filters only the spans the moved scatterers, the needle and its shadow reach and
# copies the rest from a cache: it must agree with the whole field computed afresh.


def _partly_moved(rend: UltrasoundRenderer) -> tuple[np.ndarray, np.ndarray]:
    """A smooth displacement of the scatterers inside a disc (like the mesh's), and that mask."""
    rest = rend.scatterers_rest_mm
    inside = np.hypot(rest[:, 0] - 6.0, rest[:, 1] - 5.0) < 3.0
    pos = rest.copy()
    pos[inside] += 0.15 * np.sin(rest[inside, ::-1] / 1.5) + np.array([0.25, -0.1])
    return pos, inside


def _frame_from_envelope(rend: UltrasoundRenderer, env: np.ndarray) -> np.ndarray:
    grey = rend.log_scale * np.log(np.maximum(env, rend.floor_map)) + rend.offset_map
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def test_partial_frame_equals_the_whole_field_recomputed():
    cfg = _small(shadow_db=0.0)
    rend = UltrasoundRenderer(cfg, np.random.default_rng(4))
    pos, inside = _partly_moved(rend)
    assert 0.05 < inside.mean() < 0.4  # the partial path, not the all-moving one
    shaft = uc.straight_shaft(cfg, length_mm=6.0)
    frame, _ = rend.render(pos, shaft)
    ref = _frame_from_envelope(rend, rend.envelope(pos, shaft))
    diff = np.abs(frame.astype(int) - ref.astype(int))
    assert diff.max() <= 1 and (diff > 0).mean() < 0.01
    # and the speckle did move where the tissue moved (the spans were not skipped)
    plain, _ = rend.render(None, shaft)
    assert (frame != plain).mean() > 0.1


def _small_shadowed() -> object:
    return load_config(medium="gelatin", geometry=SMALL, ultrasound={"shadow_db": 10.0})


def test_frame_depends_on_the_state_only_not_on_earlier_frames():
    cfg = _small_shadowed()
    pos, _ = _partly_moved(UltrasoundRenderer(cfg, np.random.default_rng(5)))
    a_shaft, b_shaft = uc.straight_shaft(cfg, length_mm=5.0), uc.straight_shaft(cfg, length_mm=8.0)
    used = UltrasoundRenderer(cfg, np.random.default_rng(5))
    first = used.render(pos, a_shaft)[0]
    used.render(None, b_shaft)
    used.render(used.scatterers_rest_mm + 0.3, b_shaft)  # every scatterer moved
    used.render(pos * 1.01, None)
    np.testing.assert_array_equal(used.render(pos, a_shaft)[0], first)
    fresh = UltrasoundRenderer(cfg, np.random.default_rng(5))
    np.testing.assert_array_equal(fresh.render(pos, a_shaft)[0], first)


def test_paused_needle_reuses_its_work_and_an_edited_shaft_is_redrawn():
    cfg = _small_shadowed()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(8))
    pos, inside = _partly_moved(rend)
    shaft = uc.straight_shaft(cfg, length_mm=6.0)
    rend.render(None, shaft)
    paused = rend.render(pos, shaft, movable=inside)[0]  # the tissue moved, the needle did not
    fresh = UltrasoundRenderer(cfg, np.random.default_rng(8))
    np.testing.assert_array_equal(paused, fresh.render(pos, shaft, movable=inside)[0])
    shaft.tip_mm[1] += 1.0  # the same object, edited in place: keyed by value, not identity
    longer = ShaftGeometry(shaft.base_mm.copy(), shaft.tip_mm.copy(), shaft.diameter_mm)
    edited = rend.render(pos, shaft, movable=inside)[0]
    assert not np.array_equal(edited, paused)
    np.testing.assert_array_equal(edited, fresh.render(pos, longer, movable=inside)[0])


def test_movable_mask_and_the_movable_rows_alone_give_the_same_frame():
    cfg = _small_shadowed()
    rend = UltrasoundRenderer(cfg, np.random.default_rng(6))
    pos, inside = _partly_moved(rend)
    shaft = uc.straight_shaft(cfg, length_mm=6.0)
    found = rend.render(pos, shaft)[0]  # moved set found by comparison: exactly ``inside``
    masked = rend.render(pos, shaft, movable=inside)[0]
    rows_only = rend.render(pos[inside], shaft, movable=inside)[0]
    np.testing.assert_array_equal(masked, found)
    np.testing.assert_array_equal(rows_only, found)
    # positions outside the mask are not read
    junk = pos.copy()
    junk[~inside] += 5.0
    np.testing.assert_array_equal(rend.render(junk, shaft, movable=inside)[0], found)


def test_bad_movable_mask_and_row_count_are_rejected():
    rend = UltrasoundRenderer(_small(), np.random.default_rng(0))
    pos, inside = _partly_moved(rend)
    with pytest.raises(ValueError, match="movable"):
        rend.render(pos, None, movable=inside.astype(int))
    with pytest.raises(ValueError, match="movable"):
        rend.render(pos, None, movable=inside[:-1])
    with pytest.raises(ValueError, match="shape"):
        rend.render(pos[inside][:-1], None, movable=inside)
    bad = pos[inside].copy()
    bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        rend.render(bad, None, movable=inside)


# ----------------------------------------------------------------------------- goldens
# Small seeded frames stored as PNG. Compared with a tolerance of 1 grey level on at most 0.5 %
# of pixels: float32 SIMD (exp, cos/sin, filters) may round differently across CPUs, which
# moves a value across an integer boundary now and then. Regenerate with
# NEEDLE_GYM_REGEN_GOLDEN=1 after an intended change.

GOLDEN = {
    "us_gelatin_in_plane.png": ("gelatin", {}),
    "us_water_in_plane.png": ("water", {}),
    "us_agar_misaligned.png": ("agar", {"offset_mm": -3.0, "tilt_deg": 30.0}),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_frames(name):
    medium, kw = GOLDEN[name]
    cfg = _small(medium)
    frame, _ = UltrasoundRenderer(cfg, np.random.default_rng(11)).render(
        None, uc.straight_shaft(cfg, length_mm=8.0, **kw))
    path = DATA / name
    if os.environ.get("NEEDLE_GYM_REGEN_GOLDEN"):
        DATA.mkdir(exist_ok=True)
        cv2.imwrite(str(path), frame)
    ref = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert ref is not None, f"missing golden {path}"
    diff = np.abs(frame.astype(int) - ref.astype(int))
    assert diff.max() <= 1 and (diff > 0).mean() <= 0.005


# The goldens above only guard against change. The properties below are checked on the same
# frames against the shaft's true geometry and the probe's physics, so a golden regenerated
# from a wrong renderer fails here.


def _golden_frame(name: str):
    """The golden's frame, its shaft, truth and the same renderer's needle-free frame."""
    medium, kw = GOLDEN[name]
    cfg = _small(medium)
    rend = UltrasoundRenderer(cfg, np.random.default_rng(11))
    shaft = uc.straight_shaft(cfg, length_mm=8.0, **kw)
    frame, truth = rend.render(None, shaft)
    plain, _ = rend.render()
    return cfg, rend, shaft, frame, truth, plain


def _shaft_coords(shape: tuple[int, int], px: float, shaft: ShaftGeometry):
    """Each pixel's (along, toward-the-probe) coordinates in mm, from the shaft's true base."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]] * px
    u, n = shaft.in_plane_direction(), nd.up_normal(shaft)
    rx, ry = xx - shaft.base_mm[0], yy - shaft.base_mm[1]
    return rx * u[0] + ry * u[1], rx * n[0] + ry * n[1]


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_needle_echo_lies_on_the_true_front_wall(name):
    cfg, rend, shaft, frame, truth, _ = _golden_frame(name)
    px, d = cfg.geometry.pixel_mm, shaft.diameter_mm
    s, t = _shaft_coords(frame.shape, px, shaft)
    # along the part of the shaft the truth calls visible (all of it in plane; the crossing
    # segment when misaligned), the mean grey of thin bands parallel to the true axis
    s0, s1 = (float((p - shaft.base_mm[:2]) @ shaft.in_plane_direction())
              for p in truth.visible_segment_mm)
    along = (s >= s0 + 0.5) & (s <= s1 - 0.5)
    offsets = np.arange(-1.0, 3.0 + 1e-9, px / 2)
    band = np.array([frame[along & (np.abs(t - o) <= px / 2)].mean() for o in offsets])
    k = int(np.argmax(band))
    # the brightest band is the front wall, d/2 toward the probe from the true axis (brighter
    # than the comet tail's echoes below it)
    assert abs(offsets[k] - d / 2) <= px
    # and it stands out from every parallel band 0.5 to 2.5 mm toward the probe, where nothing
    # of the needle is: only the speckle
    above = offsets >= d / 2 + 0.5
    assert band[k] - band[above].max() >= 30.0, (band[k], band[above].max())


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_needle_draws_nothing_past_its_true_tip(name):
    cfg, rend, shaft, frame, truth, plain = _golden_frame(name)
    px = cfg.geometry.pixel_mm
    # the beam is vertical: every echo of the needle (wall, comet tail, bevel) and its shadow
    # lie in the columns of its body, whose front wall ends d/2 past the tip's axis point,
    # spread by the lateral PSF, whose kernel reaches 3 sigma (+ a pixel of rounding each)
    body_x = shaft.tip_mm[0] + abs(nd.up_normal(shaft)[0]) * shaft.diameter_mm / 2
    sigma = float(lateral_fwhm_mm(cfg.ultrasound, float(shaft.tip_mm[1]))) / FWHM_PER_SIGMA
    beyond = np.arange(frame.shape[1]) * px >= body_x + 3.0 * sigma + 2 * px
    assert beyond.sum() >= 10  # the frame holds a strip past the tip
    diff = np.abs(frame[:, beyond].astype(int) - plain[:, beyond].astype(int))
    assert diff.max() <= 1  # the needle-free speckle (1: float32 rounding)
    if truth.misaligned:
        return
    # in plane, the wall's echo runs all the way to the tip: along the front-wall line it
    # falls 6 dB below the shaft's level (half the amplitude: a step edge's blurred end) at
    # the true tip
    s, t = _shaft_coords(frame.shape, px, shaft)
    length = float(np.linalg.norm(shaft.tip_mm[:2] - shaft.base_mm[:2]))
    wall = np.abs(t - shaft.diameter_mm / 2) <= px
    ss = np.arange(length - 3.0, length + 1.5, 0.02)
    profile = np.array([frame[wall & (np.abs(s - v) <= 0.06)].mean() for v in ss])
    level = np.median(profile[ss < length - 0.5])
    end = ss[np.flatnonzero(profile >= level - 6.0 * rend.grey_per_db)[-1]]
    assert abs(end - length) <= 1.5 * px, (end, length)


@pytest.mark.parametrize(("attenuation", "tgc"), [(0.2, 0.0), (0.5, 0.8), (0.5, 1.0)])
def test_deeper_tissue_is_darker_by_the_uncompensated_round_trip_attenuation(attenuation, tgc):
    # attenuation in dB/cm/MHz over the round trip (2 z), of which TGC undoes the fraction tgc:
    # the speckle's median (a fixed offset of fully developed speckle's log) falls with depth
    # at -(1 - tgc) 2 alpha f dB/cm; measured on one needle- and lesion-free frame
    cfg = load_config(medium="agar", geometry={"image_width_px": 160, "image_height_px": 480},
                      ultrasound={"attenuation_db_cm_mhz": attenuation,
                                  "tgc_compensation_frac": tgc, "lesion_radius_mm": 0.0})
    rend = UltrasoundRenderer(cfg, np.random.default_rng(2))
    frame, _ = rend.render()
    depth_cm = np.arange(frame.shape[0]) * cfg.geometry.pixel_mm / 10.0
    median_db = np.median(frame, axis=1) / rend.grey_per_db
    rows = slice(40, None)  # clear of the near field's first rows
    slope = np.polyfit(depth_cm[rows], median_db[rows], 1)[0]
    want = -(1.0 - tgc) * 2.0 * attenuation * cfg.ultrasound.center_frequency_mhz
    assert slope == pytest.approx(want, abs=0.25)


# ----------------------------------------------------------------------------- bent shaft


def _bent_shaft(cfg, r_mm: float = 100.0, length_mm: float = 30.0, pieces: int = 16,
                z0: float = 0.0, z1: float = 0.0, sign: int = 1) -> tuple[ShaftGeometry, object]:
    g = cfg.geometry
    path = ArcPath(np.asarray(g.entry_mm, float), axis_direction(g.insertion_angle_deg),
                   1.0 / r_mm if r_mm else 0.0, sign)
    s = np.linspace(0.0, length_mm, pieces + 1)
    v = np.column_stack([path.point(s), z0 + (z1 - z0) * s / length_mm])
    return ShaftGeometry(v[0], v[-1], cfg.needle.diameter_mm, v[1:-1]), path


def _echo_offset_px(frame, path, d_mm, px, length_mm=30.0):
    """Per column under the shaft: the brightest row minus the front wall's row on ``path``."""
    s = np.linspace(0.0, length_mm, 3001)
    line, t = path.point(s), path.tangent(s)
    front = line - (d_mm / 2) * np.column_stack([-t[:, 1], t[:, 0]])  # toward the probe
    cols = np.arange(int(line[0, 0] / px) + 15, int(line[-1, 0] / px) - 15)
    wall = np.interp(cols * px, front[:, 0], front[:, 1]) / px
    chord = np.interp(cols * px, front[[0, -1], 0], front[[0, -1], 1]) / px
    return np.argmax(frame[:, cols], axis=0) - wall, wall - chord


@pytest.mark.parametrize("sign", [1, -1])
def test_bent_shaft_echo_lies_along_the_arc(sign):
    cfg = load_config(medium="water")  # nothing but the needle in the frame
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    px, d = cfg.geometry.pixel_mm, cfg.needle.diameter_mm
    # the renderer's own bias: the brightest row of a straight line's echo sits a pixel or so
    # above its front wall (the tilted PSF)
    straight, line = _bent_shaft(cfg, r_mm=0.0)
    bias = float(np.median(_echo_offset_px(rend.render(None, straight)[0], line, d, px)[0]))
    assert abs(bias) < 2.0
    shaft, path = _bent_shaft(cfg, r_mm=200.0, sign=sign)  # its sagitta: 7 px over 30 mm
    frame, truth = rend.render(None, shaft)
    off, sagitta = _echo_offset_px(frame, path, d, px)
    assert np.percentile(np.abs(off - bias), 95) <= 1.5
    assert np.max(np.abs(off - bias)) <= 2.5
    assert np.max(np.abs(sagitta)) > 6.0  # and the straight chord would be far off
    assert truth.tip_visible and not truth.misaligned
    np.testing.assert_allclose(truth.visible_tip_mm, shaft.tip_mm[:2])


def test_bent_shaft_in_straight_pieces_renders_as_the_straight_shaft():
    cfg = load_config(medium="gelatin")
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    straight = uc.straight_shaft(cfg, length_mm=30.0)
    pieces, _ = _bent_shaft(cfg, r_mm=0.0)  # collinear bends: the same line in 16 pieces
    assert not pieces.is_straight
    a, _ = rend.render(None, straight)
    b, _ = rend.render(None, pieces)
    diff = np.abs(a.astype(int) - b.astype(int))
    assert diff.mean() < 0.05 and np.percentile(diff, 99.9) <= 3


def test_bent_shaft_misaligned_truth_and_cache_by_value():
    cfg = load_config(medium="gelatin")
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    shaft, path = _bent_shaft(cfg, z0=-3.0, z1=3.0)  # crosses the plane half way
    frame, truth = rend.render(None, shaft)
    assert truth.misaligned and truth.needle_visible and not truth.tip_visible
    seg = truth.visible_segment_mm
    np.testing.assert_allclose(shaft.plane_crossing_mm()[:2], path.point(15.0), atol=1e-9)
    ends = [float(np.linalg.norm(p - path.entry_mm)) for p in seg]
    assert ends[0] < float(np.linalg.norm(path.point(15.0) - path.entry_mm)) < ends[1]
    # the needle cache is keyed by the bends too: same ends, other bends, another frame
    flat, _ = _bent_shaft(cfg)
    first, _ = rend.render(None, flat)
    moved = flat.bends_mm.copy()
    moved[:, 1] += 0.3
    other, _ = rend.render(None, ShaftGeometry(flat.base_mm, flat.tip_mm, flat.diameter_mm,
                                               moved))
    assert not np.array_equal(first, other)
    np.testing.assert_array_equal(rend.render(None, flat)[0], first)


def test_bent_shaft_shadow_follows_the_wall():
    cfg = load_config(medium="agar")
    us, px = cfg.ultrasound, cfg.geometry.pixel_mm
    shaft, path = _bent_shaft(cfg)
    h = (cfg.geometry.image_height_px, cfg.geometry.image_width_px)
    rend = UltrasoundRenderer(cfg, np.random.default_rng(0))
    sh = nd.shadow_of(us, h, px, shaft, rend.grey_per_db)
    assert sh is not None and sh.knots is not None and len(sh.knots) > 5
    s = np.linspace(0.0, 30.0, 3001)
    arc, t = path.point(s), path.tangent(s)
    back = arc + (cfg.needle.diameter_mm / 2) * np.column_stack([-t[:, 1], t[:, 0]])
    cols = np.arange(sh.c0, sh.c1)
    inside = (cols * px > back[0, 0]) & (cols * px < back[-1, 0])
    expected = np.interp(cols[inside] * px, back[:, 0], back[:, 1]) / px
    np.testing.assert_allclose(sh.start[inside], expected, atol=0.1)
    # drawn: the map equals fade_at everywhere below r0 (the straight shadow's invariant)
    frame = np.full(h, 200, np.uint8)
    sh.draw(frame)
    rows = np.arange(sh.r0, h[0], dtype=np.float32)[:, None]
    want = 200 - sh.fade_at(np.broadcast_to(rows, (len(rows), sh.c1 - sh.c0)), slice(None))
    np.testing.assert_array_equal(frame[sh.r0:, sh.c0:sh.c1], want.astype(np.uint8))
