"""Table I's measurement: the frames are seeded, the report has the renamed keys and aliases.

No figure is asserted (they are this machine's timings), only the structure and the results.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from needle_gym.config import load_config
from needle_gym.localization import STEP_NAMES
from needle_gym.paper.table1 import (
    DEPRECATED_ALIASES,
    measure_mode,
    rendered_frames,
    synthetic_frames,
    timing_report,
)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_frames_are_seeded(cfg):
    for make in (synthetic_frames, rendered_frames):
        a = make(3, np.random.default_rng(5), cfg)
        b = make(3, np.random.default_rng(5), cfg)
        c = make(3, np.random.default_rng(6), cfg)
        shape = (cfg.geometry.image_height_px, cfg.geometry.image_width_px)
        assert all(f.shape == shape and f.dtype == np.uint8 for f in a)
        assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
        assert not np.array_equal(a[0], c[0])


def test_synthetic_needle_advances_along_the_axis(cfg):
    frames = synthetic_frames(2, np.random.default_rng(0), cfg)
    # the last frame's needle is longer: more bright pixels
    assert (frames[1] >= 200).sum() > (frames[0] >= 200).sum()


def test_measure_mode_reports_the_best_executor_under_new_and_old_names(cfg):
    frames = synthetic_frames(4, np.random.default_rng(0), cfg)
    res = measure_mode("fast", frames, n_bins=3, repeats=1, cfg=cfg, progress=False)
    assert [s["name"] for s in res["steps"]] == list(STEP_NAMES)
    bins = [s["bin"] for s in res["steps"]]
    assert bins == sorted(bins) and set(bins) <= {1, 2, 3}
    assert res["executor"] in res["_extra"]["per_kind_ms"]
    assert res["best_executor_ms_per_frame"] == res["_extra"]["per_kind_ms"][res["executor"]]
    for old, new in DEPRECATED_ALIASES.items():
        assert res[old] == res[new]
    assert res["_extra"]["identical"]
    report = timing_report({"fast": res})
    assert report["identical_outputs"] and report["deprecated_keys"] == DEPRECATED_ALIASES
    assert "_extra" not in report["fast"]
    json.dumps(report)


def test_measure_mode_rejects_no_frames(cfg):
    with pytest.raises(ValueError):
        measure_mode("fast", [], n_bins=2, repeats=1, cfg=cfg)
