"""The CNN localizer: read-out, encodings, the dataset, a tiny training run, the plug-in."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.localization import cnn
from needle_gym.localization.cnn_data import make_sample, place_target, render_sample, sample_seeds
from needle_gym.localization.cnn_train import config_hash, load_train_config, mirror, train
from needle_gym.localization.plugins import LocalizerPrior, make_localizer
from needle_gym.localization.scan_area import find_scan_area, whole_frame
from needle_gym.localization.types import LocalizationResult

torch = pytest.importorskip("torch")

SIZE = (160, 120)


def shaft_frame(tip, angle_deg, length_px=150.0, sigma_px=1.2, shape=(480, 640), noise=4.0):
    """A grey frame with a bright, blurred shaft ending at ``tip`` (px) along ``angle_deg``."""
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    rel_x, rel_y = xx - tip[0], yy - tip[1]
    along = rel_x * d[0] + rel_y * d[1]  # 0 at the tip, negative toward the entry
    across = -rel_x * d[1] + rel_y * d[0]
    ends = 0.5 * (1 - np.tanh(along / sigma_px)) * 0.5 * (1 + np.tanh((along + length_px) / 3))
    img = 40 + 160 * np.exp(-0.5 * (across / sigma_px) ** 2) * ends
    img += np.random.default_rng(0).normal(0, noise, shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def copy_weights(src, dst):
    """The weights and metadata of ``src`` copied into ``dst`` (without any export); the copy."""
    for name in ("cnn.pt", "cnn.json"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst / "cnn.pt"


def trained_weights_of(tmp):
    """A copy of ``tmp``'s weights holding the first network alone, with its metadata."""
    state = torch.load(tmp / "cnn.pt", weights_only=True)
    out = tmp / "first_only.pt"
    torch.save(state["net"], out)
    meta = json.loads((tmp / "cnn.json").read_text())
    meta.pop("refiner")
    (tmp / "first_only.json").write_text(json.dumps(meta))
    return out


def gaussian(shape, centre, sigma=1.0):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    return np.exp(-((xx - centre[0]) ** 2 + (yy - centre[1]) ** 2) / (2 * sigma**2))


@pytest.mark.parametrize("centre", [(10.3, 7.8), (31.49, 2.5), (5.0, 20.0), (12.77, 12.21)])
def test_the_sub_pixel_read_out_recovers_a_gaussian_peak(centre):
    x, y, value = cnn.subpixel_peak(gaussian((30, 40), centre, 1.2))
    assert x == pytest.approx(centre[0], abs=1e-6) and y == pytest.approx(centre[1], abs=1e-6)
    assert value > 0.7


def test_a_peak_at_the_edge_keeps_its_cell_on_that_axis():
    heat = gaussian((20, 20), (0.0, 9.4))
    x, y, _ = cnn.subpixel_peak(heat)
    assert x == 0.0 and y == pytest.approx(9.4, abs=1e-6)


@pytest.mark.parametrize("angle", [0.0, 12.5, 89.0, 91.0, 172.0, 181.0, 269.9, 300.0, 359.5])
def test_the_angle_encoding_round_trips_with_its_sense(angle):
    assert cnn.decode_angle(cnn.encode_angle(angle)) == pytest.approx(angle % 360.0, abs=1e-4)
    # noise on the axis part does not flip the sense
    noisy = cnn.encode_angle(angle) + np.array([0.05, -0.05, 0.3, -0.3], np.float32)
    err = (cnn.decode_angle(noisy) - angle + 180.0) % 360.0 - 180.0
    assert abs(err) < 5.0


def test_the_shaft_map_axis_is_its_line():
    prob = np.zeros((60, 80))
    t = np.linspace(0, 40, 200)
    for c, r in zip(10 + t * np.cos(np.radians(25)), 5 + t * np.sin(np.radians(25)), strict=True):
        prob[int(round(r)), int(round(c))] = 1.0
    angle, centre = cnn.axis_from_map(prob)
    assert angle == pytest.approx(25.0, abs=1.0)
    assert centre == pytest.approx([10 + 20 * np.cos(np.radians(25)),
                                    5 + 20 * np.sin(np.radians(25))], abs=1.0)  # fmt: skip
    assert cnn.axis_from_map(np.zeros((60, 80))) is None


def test_the_letterbox_maps_points_both_ways_and_keeps_angles():
    grey = np.zeros((845, 1080), np.uint8)
    img, box = cnn.letterbox(grey, (40, 60, 900, 700), SIZE)
    assert img.shape == (SIZE[1], SIZE[0])
    pts = np.array([[40.0, 60.0], [939.0, 759.0], [500.0, 400.0]])
    np.testing.assert_allclose(box.to_frame(box.to_input(pts)), pts, atol=1e-9)
    d = box.to_input(pts[1]) - box.to_input(pts[0])
    assert np.degrees(np.arctan2(d[1], d[0])) == pytest.approx(
        np.degrees(np.arctan2(699.0, 899.0)), abs=1e-9)


@pytest.mark.parametrize("resize", cnn.RESIZES)
@pytest.mark.parametrize(("frame_wh", "input_wh"), [((640, 480), (160, 120)),
                                                     ((533, 400), (160, 120)),
                                                     ((300, 240), (150, 120)),
                                                     ((100, 80), (160, 128))])  # fmt: skip
def test_either_shrink_keeps_a_spot_where_the_letterbox_says(resize, frame_wh, input_wh):
    (w, h), (nw, nh) = frame_wh, input_wh
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    spot = np.array([0.37 * w, 0.61 * h])
    img = (200 * np.exp(-((xx - spot[0]) ** 2 + (yy - spot[1]) ** 2) / (2 * (w / 40) ** 2)))
    out = cnn.shrink(img.astype(np.uint8), (nw, nh), resize).astype(float)
    assert out.shape == (nh, nw)
    rows, cols = np.mgrid[0:nh, 0:nw]
    centroid = np.array([(out * cols).sum(), (out * rows).sum()]) / out.sum()
    expected = (spot + 0.5) * np.array([nw / w, nh / h]) - 0.5  # pixel centres on centres
    np.testing.assert_allclose(centroid, expected, atol=0.03)


def test_standardize_scales_each_image_over_its_non_black_pixels():
    rng = np.random.default_rng(3)
    images = rng.integers(1, 256, (3, 24, 32)).astype(np.uint8)
    images[0, :, :8] = 0  # a black margin: left out of the mean and spread
    images[2] = 0  # all black: stays zero
    out = cnn.standardize(images)
    assert out.dtype == np.float32 and out.shape == images.shape
    for img, o in zip(images[:2], out[:2], strict=True):
        data = img[img > 0].astype(np.float64)
        want = (img - data.mean()) / np.sqrt(data.var() + 1.0)
        np.testing.assert_allclose(o, want, rtol=1e-5, atol=1e-5)
    assert not out[2].any()
    np.testing.assert_allclose(cnn.standardize(images.astype(np.float32)), out, atol=1e-5)


def test_an_unknown_shrink_is_refused():
    with pytest.raises(ValueError, match="resize"):
        cnn.shrink(np.zeros((40, 40), np.uint8), (20, 20), "nearest")
    with pytest.raises(ValueError, match="resize"):
        cnn.build_net({"resize": "nearest"})


@pytest.mark.parametrize("stride", cnn.MAPS_STRIDES)
def test_the_training_target_reads_back_to_the_tip_at_either_map_stride(stride):
    from needle_gym.localization.cnn_data import Sample
    from needle_gym.localization.cnn_train import _gauss_maps

    tip, angle = np.array([97.3, 41.6]), 30.0
    base = tip - 40.0 * np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    sample = Sample(np.zeros((SIZE[1], SIZE[0]), np.uint8), True, tip, np.stack([base, tip]),
                    angle, 0.3, "in_plane", 0)  # fmt: skip
    target, _ = _gauss_maps([sample], (SIZE[1] // stride, SIZE[0] // stride))
    eps = 1e-6
    maps = np.log((target[0] + eps) / (1.0 - target[0] + eps))
    r = cnn.read_out(maps, 5.0, cnn.encode_angle(angle), stride=stride)
    assert np.hypot(*(r.tip_in - tip)) < 0.05  # input px, either stride
    assert abs(r.angle_deg - angle) < 1.0
    net = cnn.build_net({"maps_stride": stride})
    out = net(torch.zeros(1, 1, SIZE[1], SIZE[0]))[0]
    assert tuple(out.shape[-2:]) == target.shape[-2:]
    with pytest.raises(ValueError, match="maps_stride"):
        cnn.build_net({"maps_stride": 3})


@pytest.fixture(scope="module")
def data():
    return load_train_config()["data"]


def test_the_generator_is_reproducible_and_refuses_the_test_split(data):
    seed = sample_seeds("train", 0, 3)[2]
    a, b = make_sample(seed, data, SIZE), make_sample(seed, data, SIZE)
    np.testing.assert_array_equal(a.image, b.image)
    np.testing.assert_array_equal(a.tip, b.tip)
    assert a.seed == seed and a.image.shape == (SIZE[1], SIZE[0])
    other = make_sample(sample_seeds("train", 0, 4)[3], data, SIZE)
    assert not np.array_equal(a.image, other.image)
    with pytest.raises(ValueError, match="test split is for the reported benchmark only"):
        sample_seeds("test", 0, 3)
    assert sample_seeds("tune", 0, 1)[0] != sample_seeds("train", 0, 1)[0]


def test_the_labels_follow_the_renderers_truth_through_every_step(data):
    seeds = sample_seeds("train", 0, 30)
    checked = 0
    for seed in seeds:
        r = render_sample(seed, data)
        s = make_sample(seed, data, SIZE)
        if r["tip"] is None:
            assert not s.present and np.isnan(s.tip).all()
            continue
        if not s.present:  # a tip the scan area leaves out
            continue
        # the label is the visible tip of the displayed frame, letterboxed
        img, box, _ = cnn.prepare(r["image"], r["pixel_mm"], SIZE)
        np.testing.assert_allclose(s.tip, box.to_input(r["tip"]), atol=1e-9)
        np.testing.assert_allclose(s.segment[1], s.tip, atol=1e-6)
        # the echo is there: the label sits on the brightest part of its neighbourhood
        x, y = np.round(s.tip).astype(int)
        near = s.image[max(0, y - 2): y + 3, max(0, x - 2): x + 3].astype(float)
        assert near.max() > np.median(s.image[s.image > 0]) if (s.image > 0).any() else True
        # the direction points from the shaft's entry end toward the tip
        d = s.segment[1] - s.segment[0]
        if np.hypot(*d) > 3.0:
            seg_angle = np.degrees(np.arctan2(d[1], d[0]))
            assert abs((seg_angle - s.angle_deg + 180.0) % 360.0 - 180.0) < 2.0
        checked += 1
    assert checked >= 8


TARGETS = {"ahead_fraction": 1.0, "gap_mm": [2.0, 2.0], "across_mm": [0.0, 0.0],
           "radius_mm": [3.0, 3.0], "lesion_echogenicity_db": [-9.0, -9.0],
           "bead_echogenicity_db": [8.0, 8.0]}


@pytest.mark.parametrize("medium", ["agar", "water"])
def test_a_target_drawn_ahead_lies_on_the_needles_line_past_its_tip(medium):
    from needle_gym.config import load_config
    from needle_gym.geometry import ShaftGeometry

    cfg = load_config(medium=medium)
    shaft = ShaftGeometry(np.array([2.0, 3.0, 0.0]), np.array([14.0, 8.0, 0.0]), 0.8)
    out = place_target(TARGETS, cfg, shaft, (50.0, 38.0), np.random.default_rng(0))
    d = np.array([12.0, 5.0]) / 13.0
    np.testing.assert_allclose(out.geometry.target_mm, [14.0, 8.0] + 5.0 * d, atol=1e-9)
    assert out.ultrasound.lesion_radius_mm == 3.0
    if cfg.ultrasound.bead_density_per_mm2 > 0.0:  # a fluid's target is its bright bead
        assert out.ultrasound.bead_echogenicity_db == 8.0
        assert out.ultrasound.lesion_echogenicity_db == cfg.ultrasound.lesion_echogenicity_db
    else:
        assert out.ultrasound.lesion_echogenicity_db == -9.0
    free = place_target({**TARGETS, "ahead_fraction": 0.0}, cfg, shaft, (50.0, 38.0),
                        np.random.default_rng(0))  # fmt: skip
    assert not np.allclose(free.geometry.target_mm, out.geometry.target_mm)


def test_training_frames_show_the_target_where_the_config_puts_it(data):
    seeds = sample_seeds("train", 0, 20)
    seed = next(s for s in seeds if render_sample(s, data)["tip"] is not None)
    plain = render_sample(seed, data)
    with_target = render_sample(seed, {**data, "targets": TARGETS})
    # the same scene and labels (the target draws from a stream of its own), its target moved
    np.testing.assert_array_equal(plain["tip"], with_target["tip"])
    assert plain["pixel_mm"] == with_target["pixel_mm"]
    assert not np.array_equal(plain["image"], with_target["image"])


def test_long_shafts_lengthen_the_shafts_they_draw_and_leave_the_rest_of_the_frame(data):
    without = {k: v for k, v in data.items() if k != "long_shafts"}
    plain = {**without, "kinds": {}, "look_fraction": 0.0, "zoom_fraction": 0.0,
             "compound_fraction": 0.0, "distractors": {**data["distractors"], "fraction": 0.0},
             "insert_mm": [2.0, 2.0]}  # fmt: skip
    never = {**plain, "long_shafts": {"fraction": 0.0, "insert_mm": [40.0, 40.0]}}
    always = {**plain, "long_shafts": {"fraction": 1.0, "insert_mm": [40.0, 40.0]}}
    checked = 0
    for seed in sample_seeds("train", 0, 10):
        a, b, c = (render_sample(seed, d) for d in (plain, never, always))
        # a fraction of 0 draws the frame a config without the key draws
        np.testing.assert_array_equal(a["image"], b["image"])
        assert a["pixel_mm"] == c["pixel_mm"] and a["angle_deg"] == c["angle_deg"]
        if a["tip"] is None or c["tip"] is None:
            continue
        short, long = (float(np.linalg.norm(np.subtract(*r["segment"]))) * r["pixel_mm"]
                       for r in (a, c))  # fmt: skip
        assert short < 4.0 and long > 15.0  # cut at the frame, but far longer than 2 mm
        np.testing.assert_allclose(a["segment"][0], c["segment"][0], atol=1e-6)  # same entry
        checked += 1
    assert checked >= 4


def test_a_shaft_entering_the_plane_shows_its_tip_end_only(data):
    # the same scene in plane and tilted so that its base lies 4 mm off a 1 mm thick slice:
    # the tip (in the plane) is the same; the visible shaft is the stretch near it
    plain = {**data, "kinds": {}, "look_fraction": 0.0, "zoom_fraction": 0.0,
             "compound_fraction": 0.0, "distractors": {**data["distractors"], "fraction": 0.0},
             "ultrasound": {**data["ultrasound"], "slice_thickness_mm": [1.0, 1.0]},
             "entering_base_z_mm": [4.0, 4.0]}  # fmt: skip
    entering = {**plain, "kinds": {"entering": 1.0}}
    checked = 0
    for seed in sample_seeds("train", 0, 12):
        a, b = render_sample(seed, plain), render_sample(seed, entering)
        assert a["kind"] == "in_plane" and b["kind"] == "entering"
        if a["tip"] is None or b["tip"] is None:
            continue
        full, shown = (float(np.linalg.norm(np.subtract(*r["segment"]))) for r in (a, b))
        if full < 60.0:  # a short shaft may lie within the slice all along
            continue
        assert np.linalg.norm(np.subtract(a["tip"], b["tip"])) < 1.5
        assert shown < 0.6 * full
        checked += 1
    assert checked >= 3


def test_an_in_plane_tip_label_leaves_a_shaft_that_leaves_the_plane_without_a_tip(data):
    # the tip 3 mm off a 1 mm thick slice: the shaft shows up to where it leaves the plane
    base = {**data, "look_fraction": 0.0, "zoom_fraction": 0.0, "compound_fraction": 0.0,
            "distractors": {**data["distractors"], "fraction": 0.0},
            "ultrasound": {**data["ultrasound"], "slice_thickness_mm": [1.0, 1.0]},
            "misaligned_tip_z_mm": [3.0, 3.0]}  # fmt: skip
    leaving = {**base, "kinds": {"misaligned": 1.0}}
    in_plane = {**base, "kinds": {}, "tip_label": "in_plane"}
    checked = 0
    for seed in sample_seeds("train", 0, 8):
        seen = render_sample(seed, leaving)  # the default label: the visible end
        if seen["tip"] is None:
            continue
        assert render_sample(seed, {**leaving, "tip_label": "in_plane"})["tip"] is None
        plain = render_sample(seed, in_plane)  # a tip in the plane keeps its label
        np.testing.assert_array_equal(plain["tip"], render_sample(seed, {**in_plane, "tip_label":
                                                                 "visible_end"})["tip"])
        checked += 1
    assert checked >= 3
    with pytest.raises(ValueError, match="data.tip_label 'tip'"):
        render_sample(0, {**base, "tip_label": "tip"})


def test_mirroring_moves_the_labels_with_the_pixels(data):
    s = next(make_sample(x, data, SIZE) for x in sample_seeds("train", 0, 20)
             if make_sample(x, data, SIZE).present)  # fmt: skip
    (m,) = mirror([s], np.array([True]), np.array([True]))
    h, w = s.image.shape
    np.testing.assert_array_equal(m.image, s.image[::-1, ::-1])
    np.testing.assert_allclose(m.tip, [w - 1 - s.tip[0], h - 1 - s.tip[1]])
    assert (m.angle_deg - (s.angle_deg + 180.0)) % 360.0 == pytest.approx(0.0, abs=1e-9)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny training run (seconds): its summary and where it wrote the weights."""
    tmp = tmp_path_factory.mktemp("cnn")
    cfg = load_train_config(frames=48, val_frames=16, epochs=3, batch=16, workers=1, threads=1)
    cfg["network"]["channels"] = [4, 8, 8]
    del cfg["refiner"]  # the first network alone (the refiner's own fixture is below)
    summary = train(cfg, tmp / "run", weights=tmp / "cnn.pt", meta_path=tmp / "cnn.json",
                    log=lambda _: None)  # fmt: skip
    return summary, tmp


def test_a_tiny_training_run_lowers_the_loss_and_writes_weights_that_load(trained):
    summary, tmp = trained
    assert summary["final_train_loss"] < summary["first_train_loss"]
    assert (tmp / "run" / "training_curve.png").stat().st_size > 1000
    meta = json.loads((tmp / "cnn.json").read_text())
    assert meta["frames"] == 48 and meta["train_split"] == "train" and meta["val_split"] == "tune"
    assert meta["config_hash"] == summary["config_hash"] and meta["arch"]["channels"] == [4, 8, 8]
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    assert cnn.parameter_count(loc.net) == meta["parameters"]
    frame = np.random.default_rng(0).integers(0, 255, (480, 640)).astype(np.uint8)
    res = loc.localize(frame, 0.08, LocalizerPrior())
    assert isinstance(res, LocalizationResult)
    if res.detected:
        assert np.isfinite(res.tip_px).all() and 0.0 <= res.confidence <= 1.0
        np.testing.assert_allclose(res.tip_mm, res.tip_px * 0.08)
    else:
        assert res.reason.startswith("cnn:")


def test_training_refuses_the_test_split(trained, tmp_path):
    cfg = load_train_config(frames=4, val_frames=2, epochs=1)
    with pytest.raises(ValueError, match="test split"):
        train(cfg, tmp_path, weights=tmp_path / "w.pt", meta_path=tmp_path / "w.json",
              train_split="test")  # fmt: skip
    assert not (tmp_path / "w.pt").exists()


@pytest.mark.parametrize(("frame", "reason"), [
    (np.zeros((0, 0), np.uint8), "smaller than"),
    (np.zeros((480, 640), np.float32), "dtype float32"),
    (np.full((480, 640), np.nan), "dtype float64"),
    (np.zeros((480, 640, 2), np.uint8), "shape"),
    (np.zeros((8, 640), np.uint8), "smaller than"),
    ("not a frame", "numpy array"),
])  # fmt: skip
def test_bad_frames_are_a_clear_miss(trained, frame, reason):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    res = loc.localize(frame, 0.08, LocalizerPrior())
    assert not res.detected and reason in res.reason and res.tip_px is None


def test_a_blank_frame_is_not_detected(trained):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    for grey in (0, 255):
        res = loc.localize(np.full((480, 640), grey, np.uint8), 0.08, LocalizerPrior())
        assert not res.detected and res.tip_px is None and res.reason.startswith("cnn:")


def test_odd_sizes_and_colour_frames_run(trained):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    rng = np.random.default_rng(1)
    for shape in ((17, 999), (481, 641), (300, 200, 3), (120, 90, 1)):
        res = loc.localize(rng.integers(0, 255, shape).astype(np.uint8), 0.1, LocalizerPrior())
        assert isinstance(res.detected, bool)
        assert res.tip_px is None or np.isfinite(res.tip_px).all()


def test_the_shipped_weights_are_their_configs_and_load_with_both_networks():
    meta = json.loads(cnn.META_FILE.read_text())
    cfg = load_train_config()
    assert meta["config"] == cfg and meta["config_hash"] == config_hash(cfg)
    assert meta["train_split"] == "train" and meta["val_split"] == "tune"
    loc = cnn.CNNLocalizer()
    assert loc.refiner is not None and cnn.parameter_count(loc.net) == meta["parameters"]
    assert cnn.parameter_count(loc.refiner) == meta["refiner_parameters"]


def test_missing_weights_name_the_command_that_trains_them(tmp_path, monkeypatch):
    monkeypatch.setattr(cnn, "WEIGHTS_FILE", tmp_path / "absent.pt")
    with pytest.raises(cnn.WeightsMissing, match="needle-gym train-localizer"):
        make_localizer("cnn")
    env = gym.make("NeedleInsert-v0", localizer="cnn")
    with pytest.raises(ValueError, match="needle-gym train-localizer"):
        env.reset(seed=0)  # the localizer is built with the episode
    (tmp_path / "absent.pt").write_bytes(b"")
    with pytest.raises(cnn.WeightsMissing, match="metadata .* is missing: train it with"):
        cnn.CNNLocalizer(tmp_path / "absent.pt")


def test_cnn_runs_in_the_env_by_name(trained, monkeypatch):
    _, tmp = trained
    monkeypatch.setattr(cnn, "WEIGHTS_FILE", tmp / "cnn.pt")
    env = gym.make("NeedleInsert-v0", localizer="cnn")
    obs, info = env.reset(seed=4)
    for _ in range(3):
        obs, _, term, trunc, info = env.step(np.array([0.5], np.float32))
    assert np.isfinite(obs).all()
    assert isinstance(info["localizer"]["detected"], bool)
    assert env.unwrapped.episode.plugin is not None
    default = gym.make("NeedleInsert-v0")
    assert default.unwrapped.base_config.localizer.name == "gabor"


def test_the_onnx_backend_reads_out_what_torch_does_and_refuses_a_stale_export(trained, tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    _, tmp = trained
    weights = copy_weights(tmp, tmp_path)
    with pytest.raises(cnn.WeightsMissing, match="needle-gym export-localizer"):
        cnn.CNNLocalizer(weights, backend="onnx")
    assert cnn.export_onnx(weights) == tmp_path / "cnn.onnx"
    by_torch, by_onnx = cnn.CNNLocalizer(weights), cnn.CNNLocalizer(weights, backend="onnx")
    data = load_train_config()["data"]
    for seed in range(4):
        r = render_sample(int(sample_seeds("tune", 3, 4)[seed]), data)
        a = by_torch.localize(r["image"], r["pixel_mm"], None)
        b = by_onnx.localize(r["image"], r["pixel_mm"], None)
        assert a.detected == b.detected and a.reason == b.reason
        if a.detected:
            np.testing.assert_allclose(b.tip_px, a.tip_px, atol=1e-3)
            assert b.angle_deg == pytest.approx(a.angle_deg, abs=1e-3)
    # new weights: the export beside them is another network's, refused by name
    net = cnn.build_net(by_torch.arch)
    torch.save({k: v + 0.01 for k, v in net.state_dict().items()}, weights)
    with pytest.raises(ValueError, match="exported from other weights"):
        cnn.CNNLocalizer(weights, backend="onnx")
    with pytest.raises(ValueError, match="backend='tensorrt'"):
        cnn.CNNLocalizer(weights, backend="tensorrt")


@pytest.mark.parametrize("angle", [0.0, 27.0, 145.0, 300.0])
def test_the_refiners_crop_turns_the_shaft_onto_its_x_axis_and_maps_points_back(angle):
    frame = np.zeros((200, 300), np.uint8)
    a = np.radians(angle)
    tip = np.array([150.3, 99.6])
    for t in np.arange(0.0, 60.0, 0.25):  # a one-pixel line behind the tip
        x, y = tip - t * np.array([np.cos(a), np.sin(a)])
        if 0 <= x < 300 and 0 <= y < 200:
            frame[int(round(y)), int(round(x))] = 255
    crop, affine = cnn.crop_along(frame, tip, angle, 0.05, size=48, mm_per_px=0.1)
    c = 23.5
    bright = np.argwhere(crop > 60)  # (row, col)
    assert np.all(np.abs(bright[:, 0] - c) <= 1.5)  # the shaft runs along the crop's x axis
    assert bright[:, 1].max() <= c + 1.5  # and ends at its centre, where the tip is
    np.testing.assert_allclose(cnn.crop_to_frame(affine, [c, c]), tip, atol=1e-9)
    back = cnn.crop_to_frame(affine, cnn.frame_to_crop(affine, [[10.0, 20.0], tip]))
    np.testing.assert_allclose(back, [[10.0, 20.0], tip], atol=1e-9)


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    """A tiny run of the variant config with the refiner (seconds)."""
    tmp = tmp_path_factory.mktemp("cnn_refined")
    cfg = load_train_config(frames=48, val_frames=16, epochs=1, batch=16, workers=1,
                            threads=1)  # fmt: skip
    cfg["network"]["channels"] = [4, 8, 8]
    cfg["refiner"].update(channels=[4, 4], epochs=2, batch=8)
    summary = train(cfg, tmp / "run", weights=tmp / "cnn.pt", meta_path=tmp / "cnn.json",
                    log=lambda _: None)  # fmt: skip
    return summary, tmp


def test_a_run_with_the_refiner_saves_both_networks_and_the_localizer_runs_them(refined):
    summary, tmp = refined
    meta = json.loads((tmp / "cnn.json").read_text())
    assert meta["refiner"]["channels"] == [4, 4] and meta["refiner_parameters"] > 0
    assert summary["final_val_refined_tip_median_mm"] is not None
    assert meta["config"]["budget"] == load_train_config()["budget"] | {
        "frames": 48, "val_frames": 16, "epochs": 1, "batch": 16, "workers": 1, "threads": 1}
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    assert loc.refiner is not None
    frame = shaft_frame(np.array([400.0, 240.0]), 20.0)
    tip = loc.refine(frame, np.array([402.0, 241.0]), 20.0, 0.08)
    assert tip.shape == (2,) and np.all(np.isfinite(tip))
    # weights of the first network alone (as shipped before the refiner) run without one
    assert cnn.CNNLocalizer(trained_weights_of(tmp)).refiner is None


def test_the_onnx_export_carries_the_refiner_and_reads_out_the_same_tips(refined, tmp_path):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    _, tmp = refined
    copy_weights(tmp, tmp_path)
    cnn.export_onnx(tmp_path / "cnn.pt")
    assert (tmp_path / "cnn_refiner.onnx").is_file()
    by_torch = cnn.CNNLocalizer(tmp_path / "cnn.pt")
    by_onnx = cnn.CNNLocalizer(tmp_path / "cnn.pt", backend="onnx")
    frame = shaft_frame(np.array([400.0, 240.0]), 20.0)
    start = np.array([402.0, 241.0])
    np.testing.assert_allclose(by_onnx.refine(frame, start, 20.0, 0.08),
                               by_torch.refine(frame, start, 20.0, 0.08), atol=1e-3)


def test_a_variant_config_names_its_base_and_overrides_whole_sections(tmp_path):
    variant = tmp_path / "v.yaml"
    base = load_train_config()
    variant.write_text(f"base: {cnn.WEIGHTS_DIR.parent.parent.parent / 'configs' / 'localizer'}"
                       "/cnn.yaml\nnetwork:\n  channels: [4, 8, 8]\n")  # fmt: skip
    cfg = load_train_config(variant)
    assert cfg["network"] == {"channels": [4, 8, 8]} and cfg["data"] == base["data"]


def logit(p):
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p / (1 - p))


def network_saying(loc, frame, tip, angle_deg, presence):
    """``loc.run`` replaced by one that answers, for ``frame``, a tip heat map peaked at ``tip``
    (frame px), a shaft band behind it along ``angle_deg`` and the presence ``presence``: the
    localizer's decision judged apart from what a network learned."""
    answer = network_outputs(loc, frame, tip, angle_deg, presence)
    loc.run = lambda inputs: answer


def network_outputs(loc, frame, tip, angle_deg, presence, area=None):
    """What :func:`network_saying`'s network answers, for the input cut from ``area`` (default:
    the scan area found)."""
    _, box, _ = cnn.prepare(cnn.grey_frame(frame), 0.08, loc.size, area=area)
    h, w = loc.size[1] // loc.stride, loc.size[0] // loc.stride
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    d = np.array([np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))])
    t = cnn.to_cells(box.to_input(np.asarray(tip, float)), loc.stride)
    rx, ry = xx - t[0], yy - t[1]
    along, across = rx * d[0] + ry * d[1], -rx * d[1] + ry * d[0]
    heat = np.exp(-0.5 * (rx**2 + ry**2) / 0.8**2)
    band = (np.abs(across) < 1.0) & (along < 0) & (along > -15)
    maps = np.stack([logit(heat), np.where(band, 4.0, -4.0)])[None].astype(np.float32)
    code = cnn.encode_angle(angle_deg)[None].astype(np.float32)
    return maps, np.array([logit(presence)], np.float32), code


@pytest.mark.parametrize("presence", [0.3, 0.6])
def test_a_doubtful_presence_is_reported_only_with_an_echo_behind_the_tip(trained, presence):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([400.0, 260.0]), 25.0
    needle = shaft_frame(tip, angle)
    network_saying(loc, needle, tip, angle, presence)
    res = loc.localize(needle, 0.08, LocalizerPrior())
    assert res.detected, res.reason
    assert np.linalg.norm(res.tip_px - tip) < 1.5 and abs(res.angle_deg - angle) < 0.5
    empty = shaft_frame(tip, angle, length_px=0.0)  # the same noise, no shaft
    network_saying(loc, empty, tip, angle, presence)
    res = loc.localize(empty, 0.08, LocalizerPrior())
    assert not res.detected and "mm of echo" in res.reason


def textured_disk(centre, radius_px, shape=(480, 640), seed=1):
    """A grey frame of faint noise with a bright, speckled disk: a lesion or a fluid's bead."""
    rng = np.random.default_rng(seed)
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    inside = np.hypot(xx - centre[0], yy - centre[1]) < radius_px
    img = 20 + rng.normal(0, 3, shape) + inside * rng.gamma(2.0, 40.0, shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_the_line_contrast_tells_a_shaft_from_a_textured_disk():
    tip, angle = np.array([400.0, 260.0]), 25.0
    shaft = cnn.line_contrast(shaft_frame(tip, angle), tip, angle, 0.08)
    disk = cnn.line_contrast(textured_disk(tip, 60.0), tip, angle, 0.08)
    assert shaft > 2 * cnn.LINE_MIN_CONTRAST and disk < cnn.LINE_MIN_CONTRAST


def test_the_line_contrast_keeps_its_threshold_when_the_direction_strip_changes(monkeypatch):
    # the threshold was measured on the contrast's own strip: refining the direction on a
    # finer or coarser strip must not move it
    tip, angle = np.array([400.0, 260.0]), 25.0
    frames = [shaft_frame(tip, angle), textured_disk(tip, 60.0)]
    before = [cnn.line_contrast(f, tip, angle, 0.08) for f in frames]
    monkeypatch.setattr(cnn, "AXIS_MM_PER_PX", (0.2, 0.05))
    monkeypatch.setattr(cnn, "AXIS_HALF_WIDTH_MM", 2.0)
    assert [cnn.line_contrast(f, tip, angle, 0.08) for f in frames] == before


def test_a_doubtful_presence_needs_its_echo_to_be_a_line(trained, monkeypatch):
    # the walk along a lesion's or a bead's texture can follow as much echo as a shaft gives:
    # here it is said to, and the line's contrast decides
    from needle_gym.localization.ridge import Ridge

    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([400.0, 260.0]), 25.0
    monkeypatch.setattr(cnn, "best_axis", lambda grey, at, candidates, px: (
        angle, Ridge(0.0, 2 * cnn.ECHO_MIN_MM, 2 * cnn.ECHO_MIN_MM)))  # fmt: skip
    monkeypatch.setattr(loc, "refine", lambda grey, at, angle_deg, px: at)
    disk = textured_disk(tip, 60.0)
    network_saying(loc, disk, tip, angle, 0.6)
    res = loc.localize(disk, 0.08, LocalizerPrior())
    assert not res.detected and "no line" in res.reason, res.reason
    network_saying(loc, disk, tip, angle, cnn.PRESENT_SURE + 0.05)  # a sure network is believed
    assert loc.localize(disk, 0.08, LocalizerPrior()).detected
    needle = shaft_frame(tip, angle)
    network_saying(loc, needle, tip, angle, 0.6)
    assert loc.localize(needle, 0.08, LocalizerPrior()).detected


def test_the_planned_direction_is_tried_where_the_networks_misses_the_shaft(trained):
    # a steep shaft whose tip the network finds, its direction 30 deg off: along that no echo
    # backs a doubtful presence; along the plan the shaft is followed and the needle found
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    loc.refine = lambda grey, at, angle_deg, px: at
    tip, true_deg = np.array([300.0, 380.0]), 75.0
    frame = shaft_frame(tip, true_deg, length_px=250.0)
    network_saying(loc, frame, tip, true_deg - 30.0, 0.6)
    res = loc.localize(frame, 0.08, LocalizerPrior())
    assert not res.detected and "echo behind the tip" in res.reason, res.reason
    res = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=true_deg + 3.0))
    assert res.detected, res.reason
    assert abs(res.angle_deg - true_deg) < 1.0 and np.hypot(*(res.tip_px - tip)) < 2.0


def test_a_sure_network_is_believed_without_an_echo_and_too_faint_a_presence_is_not(trained):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([400.0, 260.0]), 25.0
    empty = shaft_frame(tip, angle, length_px=0.0)
    network_saying(loc, empty, tip, angle, cnn.PRESENT_SURE + 0.05)
    assert loc.localize(empty, 0.08, LocalizerPrior()).detected
    network_saying(loc, shaft_frame(tip, angle), tip, angle, cnn.PRESENT_MIN - 0.05)
    res = loc.localize(shaft_frame(tip, angle), 0.08, LocalizerPrior())
    assert not res.detected and "presence" in res.reason


def test_a_vertical_line_is_no_needle_however_sure_the_network(trained):
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    top = np.array([560.0, 80.0])  # a scanner's grey bar: a bright vertical band, its top end
    bar = shaft_frame(top, 270.0, length_px=200.0, sigma_px=3.0)
    network_saying(loc, bar, top, 270.0, 0.99)
    res = loc.localize(bar, 0.08, LocalizerPrior())
    assert not res.detected and "vertical line" in res.reason
    steep = 270.0 - 5.0  # a needle at 85 deg from the horizontal: the sweep's steepest
    tilted = shaft_frame(top, steep, length_px=200.0)
    network_saying(loc, tilted, top, steep, 0.99)
    assert loc.localize(tilted, 0.08, LocalizerPrior()).detected


@pytest.mark.parametrize("length_px", [150.0, 400.0])  # 12 mm, and 32 mm: past the strip's 20
def test_a_tip_read_at_the_shafts_far_end_is_moved_to_its_end_when_the_plan_points_there(
        trained, length_px):  # fmt: skip
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([420.0, 300.0]), 30.0
    frame = shaft_frame(tip, angle, length_px=length_px)
    d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    entry = tip - d * length_px  # the network says: the tip is here, the shaft behind it
    network_saying(loc, frame, entry, angle + 180.0, 0.99)
    alone = loc.localize(frame, 0.08, LocalizerPrior())
    assert np.linalg.norm(alone.tip_px - entry) < 3.0  # without a plan it cannot know
    planned = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=angle + 4.0))
    assert planned.detected and np.linalg.norm(planned.tip_px - tip) * 0.08 < 0.3
    assert abs((planned.angle_deg - angle + 180.0) % 360.0 - 180.0) < 0.5


def test_a_short_shaft_read_against_the_plan_keeps_its_tip_and_takes_the_plans_sense(trained):
    # 2 mm of shaft: the map's sense is a guess; walking on from the tip finds no echo (no far
    # end to move to), so the tip stays and the direction is the plan's, not its reverse (on
    # which PD would retract the needle it should insert)
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([420.0, 300.0]), 30.0
    frame = shaft_frame(tip, angle, length_px=25.0)
    network_saying(loc, frame, tip, angle + 180.0, 0.99)
    res = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=angle + 4.0))
    assert res.detected and np.linalg.norm(res.tip_px - tip) * 0.08 < 0.3
    assert abs((res.angle_deg - angle + 180.0) % 360.0 - 180.0) < 5.0


def test_a_sure_tip_at_the_scan_areas_edge_is_taken_for_the_entry_and_the_other_end_reported(
        trained):  # fmt: skip
    # the network, sure of a needle, puts its tip where the shaft enters the data (inside the
    # scan area's border band, outside its inner part): the tip is the echo's other end
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([420.0, 300.0]), 30.0
    d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    frame = shaft_frame(tip, angle, length_px=320.0)
    frame[:, :150] = 0  # a screen grab's black margin, and its data's bright edge line
    frame[:, 150:153] = 230
    entry = tip - d * (tip[0] - 152.0) / d[0]  # where the shaft meets the edge line
    network_saying(loc, frame, entry, angle + 180.0, 0.99)
    for prior in (LocalizerPrior(), LocalizerPrior(planned_angle_deg=angle + 3.0)):
        res = loc.localize(frame, 0.08, prior)
        assert res.detected, res.reason
        assert not res.scan_area.contains(entry) and np.hypot(*(res.tip_px - tip)) * 0.08 < 0.3
        assert abs((res.angle_deg - angle + 180.0) % 360.0 - 180.0) < 1.0
    # a plan pointing the other way: neither end fits, nothing is reported
    res = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=angle + 180.0))
    assert not res.detected and "outside the scan area" in res.reason
    # nor when the network is not sure
    network_saying(loc, frame, entry, angle + 180.0, 0.6)
    assert not loc.localize(frame, 0.08, LocalizerPrior()).detected


def black_water_frame(tip, angle_deg, floor_grey, length_px=200.0):
    """A black medium's frame: a shaft on black above a band whose noise floor time-gain
    compensation lifts to ``floor_grey`` (the only part of the data above black)."""
    frame = shaft_frame(tip, angle_deg, length_px=length_px, noise=1.0).astype(float) - 40.0
    band = np.random.default_rng(3).normal(floor_grey, 4.0, (160, 640))
    frame[320:] = np.maximum(frame[320:], band)
    return np.clip(frame, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("floor_grey, presence, length_px, found", [
    (12.0, 0.99, 200.0, True),  # a noise floor, a sure network: the needle above it is found
    (12.0, 0.6, 200.0, False),  # a doubtful network on the whole frame is not believed
    (12.0, 0.99, 0.0, False),  # nor a sure one without a line of echo behind its tip
    (80.0, 0.99, 200.0, False),  # bright data is a tissue's: its area found is the scan area
])
def test_a_black_mediums_needle_above_its_grey_deep_part_is_read_on_the_whole_frame(
        trained, floor_grey, presence, length_px, found):  # fmt: skip
    _, tmp = trained
    loc = cnn.CNNLocalizer(tmp / "cnn.pt")
    tip, angle = np.array([420.0, 200.0]), 25.0
    frame = black_water_frame(tip, angle, floor_grey, length_px)
    area = find_scan_area(frame, 0.08, 0)
    assert area.source == "found" and area.rect[1] == 320 and not area.contains(tip)
    whole = whole_frame(frame.shape)
    answers = iter([network_outputs(loc, frame, tip, angle, 0.05),  # the band: no needle
                    network_outputs(loc, frame, tip, angle, presence, area=whole)])
    loc.run = lambda inputs: next(answers)
    res = loc.localize(frame, 0.08, LocalizerPrior(planned_angle_deg=angle + 2.0))
    assert res.detected == found, res.reason
    if found:
        assert res.scan_area.source == "frame" and np.hypot(*(res.tip_px - tip)) * 0.08 < 0.3
        assert "first_network" in res.step_ms  # both passes timed
    else:
        assert "no needle" in res.reason and res.scan_area.rect == area.rect
