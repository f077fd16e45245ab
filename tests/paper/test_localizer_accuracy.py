"""The localizer's evaluation: seeded cases, their frames, and the statistics of known rows."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from needle_gym.config import MEDIA, load_config
from needle_gym.paper.localizer_accuracy import (
    KINDS,
    evaluate,
    evaluate_prior_path,
    frame_record,
    make_case,
    render_case,
    stats,
    time_per_frame,
    tip_error_mm,
)


def row(kind="in_plane", detected=True, tip=(0.0, 0.0), truth=(0.0, 0.0), angle=30.0, ref=30.0,
        pixel_mm=0.1):
    return {"kind": kind, "detected": detected, "tip_px": None if tip is None else np.array(tip),
            "truth_px": None if truth is None else np.array(truth), "angle": angle, "ref": ref,
            "pixel_mm": pixel_mm}


def without_timings(out: dict) -> dict:
    return {k: without_timings(v) if isinstance(v, dict) else v for k, v in out.items()
            if not k.startswith("ms_per_frame") and k != "fast_speedup"}


def test_stats_of_known_rows():
    rows = [
        row(tip=(3.0, 4.0)),                                # 5 px -> 0.5 mm, angle exact
        row(tip=(10.0, 10.0), truth=(10.0, 0.0), angle=31.0),  # 1.0 mm, 1 deg
        row(tip=(7.0, 7.0), truth=(7.0, 7.0), angle=179.0, ref=1.0),  # 0 mm, 2 deg (mod 180)
        row(detected=False, tip=None),                      # missed
        row(kind="misaligned", truth=None),                 # no visible tip: not scored
        row(kind="none", detected=True, truth=None),        # a false positive
        row(kind="none", detected=False, tip=None, truth=None),
    ]
    s = stats(rows)
    assert s["frames"] == 4
    assert s["detection_rate"] == 0.75
    assert s["false_positive_rate"] == 0.5
    assert s["tip_rmse_mm"] == pytest.approx(np.sqrt((0.25 + 1.0 + 0.0) / 3), abs=1e-4)
    assert s["tip_median_mm"] == 0.5
    assert s["tip_p95_mm"] == 0.95  # linear interpolation between 0.5 and 1.0
    assert s["angle_mae_deg"] == 1.0


def test_stats_uses_each_rows_pixel_spacing():
    rows = [row(tip=(10.0, 0.0), pixel_mm=0.1), row(tip=(10.0, 0.0), pixel_mm=0.3)]
    assert stats(rows)["tip_rmse_mm"] == pytest.approx(np.sqrt((1.0 + 9.0) / 2), abs=1e-4)


def test_stats_of_an_empty_group_is_none_not_nan():
    s = stats([row(kind="none", detected=False, tip=None, truth=None)])
    assert s["frames"] == 0 and s["false_positive_rate"] == 0.0
    assert s["detection_rate"] is s["tip_rmse_mm"] is s["angle_mae_deg"] is None


def test_tip_error_needs_both_tips():
    assert tip_error_mm(row(tip=(6.0, 8.0), pixel_mm=0.08)) == pytest.approx(0.8)
    assert tip_error_mm(row(detected=False, tip=None)) is None
    assert tip_error_mm(row(truth=None)) is None


def test_cases_are_seeded_and_follow_the_pattern():
    cases = [make_case(i, seed=4) for i in range(25)]
    assert cases == [make_case(i, seed=4) for i in range(25)]
    assert cases != [make_case(i, seed=5) for i in range(25)]
    assert [c["kind"] for c in cases[:5]] == [KINDS[0]] * 3 + [KINDS[1], KINDS[2]]
    assert [c["medium"] for c in cases[::5]] == list(MEDIA)
    for c in cases:
        left = 15.0 <= c["angle_deg"] <= 45.0
        assert left or 135.0 <= c["angle_deg"] <= 165.0
        assert 1.0 <= abs(c["tip_z_mm"]) <= 3.0
    json.dumps(cases)  # plain values


def test_rendered_case_is_reproducible_and_keeps_the_tip_in_the_frame():
    case = {**make_case(0, seed=2), "insert_mm": 200.0}  # far too long: clipped to the frame
    img, truth, pixel_mm = render_case(case)
    img2, truth2, _ = render_case(case)
    np.testing.assert_array_equal(img, img2)
    np.testing.assert_array_equal(truth.visible_tip_px, truth2.visible_tip_px)
    g = load_config(medium=case["medium"]).geometry
    assert pixel_mm == g.pixel_mm and img.shape == (g.image_height_px, g.image_width_px)
    margin_px = 2.0 / pixel_mm
    col, r = truth.visible_tip_px
    assert margin_px - 1 <= col <= g.image_width_px - margin_px + 1
    assert r <= g.image_height_px - margin_px + 1


def test_needle_free_case_has_no_tip():
    case = make_case(4, seed=0)
    assert case["kind"] == "none"
    _, truth, _ = render_case(case)
    assert truth.visible_tip_px is None


def test_evaluate_is_reproducible_and_records_every_frame():
    records: list[dict] = []
    out = evaluate(5, seed=1, records=records, progress=False)
    again = evaluate(5, seed=1, progress=False)
    assert without_timings(out) == without_timings(again)
    assert out["n_frames"] == 5 and set(out["by_medium"]) == set(MEDIA)
    # the first five cases are all in the first medium: 3 in plane, 1 misaligned, 1 free
    first = out["by_medium"][MEDIA[0]]
    assert first["frames"] == 3 and out["misaligned"]["frames"] <= 1
    assert all(out["by_medium"][m]["frames"] == 0 for m in MEDIA[1:])
    assert len(records) == 10 and {r["mode"] for r in records} == {"fast", "faithful"}
    json.dumps(records)
    for rec in records:
        if rec["detected"] and rec["truth_px"] is not None:
            assert rec["tip_error_mm"] is not None


def test_evaluate_rejects_no_frames():
    with pytest.raises(ValueError, match="at least 1"):
        evaluate(0, seed=0, progress=False)


def test_frame_record_rounds_points_and_error():
    rec = frame_record("fast", {**make_case(0, 0), **row(tip=(1.234, 2.0), truth=(1.0, 2.0)),
                                "reason": ""})
    assert rec["mode"] == "fast" and rec["tip_px"] == [1.23, 2.0]
    assert rec["tip_error_mm"] == pytest.approx(0.0234, abs=1e-4)


def test_prior_path_uses_the_previous_result():
    out = evaluate_prior_path(1, 3, seed=0, progress=False)
    assert out == {**out, **without_timings(evaluate_prior_path(1, 3, seed=0, progress=False))}
    assert out["frames"] == 3
    # the first frame of an insertion has no prior; the others have one when it was detected
    assert out["band_rate"] <= round(2 / 3, 4)
    if out["detection_rate"] == 1.0:
        assert out["band_rate"] == round(2 / 3, 4)
    with pytest.raises(ValueError, match="n_steps"):
        evaluate_prior_path(1, 1, seed=0, progress=False)


def test_frame_times_count_each_frames_fastest_run_and_the_calls_take_turns():
    order = []

    def busy_then_quick(name):
        seen = {}

        def call(frame):
            order.append((frame, name))
            if frame not in seen:  # the machine busy on this frame's first run only
                seen[frame] = True
                time.sleep(0.03)
        return call

    ms = time_per_frame({"a": busy_then_quick("a"), "b": busy_then_quick("b")}, [0, 1, 2])
    assert set(ms) == {"a", "b"} and max(ms.values()) < 10.0
    assert order == [(f, n) for f in (0, 1, 2) for n in ("a", "a", "a", "b", "b", "b")]
    assert time_per_frame({"a": busy_then_quick("a")}, []) == {}
    with pytest.raises(ValueError, match="repeats"):
        time_per_frame({"a": busy_then_quick("a")}, [0], repeats=0)
