"""Scanner-look evaluation and the tip-bias sweep: seeded cases, truth that follows the pixels."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.config import MEDIA
from needle_gym.paper import tip_sweep
from needle_gym.paper.scanner_look_accuracy import (
    evaluate_scanner_look,
    make_look_case,
    render_look_case,
)


def test_cases_are_seeded_and_cover_every_direction():
    cases = [make_look_case(i, 0) for i in range(60)]
    assert cases == [make_look_case(i, 0) for i in range(60)]
    assert [c["kind"] for c in cases[:5]] == ["in_plane"] * 4 + ["none"]
    quadrants = {(np.cos(np.deg2rad(c["angle_deg"])) > 0, c["up"]) for c in cases}
    assert len(quadrants) == 4  # left and right, down and up
    assert {c["compound_n"] for c in cases} == {1, 3}


def test_rendered_case_keeps_its_tip_inside_the_scan_area_and_is_reproducible():
    for i in range(8):
        case = make_look_case(i, 1)
        out, tip = render_look_case(case)
        again, tip2 = render_look_case(case)
        assert np.array_equal(out.image, again.image)
        if case["kind"] == "none":
            assert tip is None
            continue
        x, y, w, h = out.scan_rect
        assert x < tip[0] < x + w and y < tip[1] < y + h
        np.testing.assert_array_equal(tip, tip2)


def test_evaluation_reports_every_medium_with_and_without_the_angle():
    records: list = []
    out = evaluate_scanner_look(10, 0, records, progress=False)
    assert set(out["by_medium"]) == set(MEDIA) == set(out["no_angle_by_medium"])
    assert len(records) == 20 and {r["mode"] for r in records} == {"fast", "fast_no_angle"}
    water = out["by_medium"]["water"]
    assert water["frames"] == 4 and water["detection_rate"] is not None
    with pytest.raises(ValueError):
        evaluate_scanner_look(0, 0)


def test_tip_sweep_reports_each_setting_and_rule(monkeypatch):
    monkeypatch.setattr(tip_sweep, "SETTINGS", {"base": {}, "wide_beam": {"aperture_mm": 4.0}})
    monkeypatch.setattr(tip_sweep, "PIXELS_MM", (0.1,))
    out = tip_sweep.tip_bias_sweep(2, 0, progress=False)
    assert set(out) == {"base@0.1", "wide_beam@0.1"}
    base = out["base@0.1"]["response@0.35"]
    assert base["detected"] == 2 and abs(base["along_median_mm"]) < 0.5
