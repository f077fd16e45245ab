"""One picture language: the same mark and colour for the same thing in every overlay."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.envs.overlay import MARKS, draw_legend, draw_mark


def blank(h: int = 120, w: int = 200) -> np.ndarray:
    return np.zeros((h, w, 3), np.uint8)


@pytest.mark.parametrize("kind", ["true_tip", "estimate", "kalman", "target"])
def test_each_point_mark_is_drawn_in_its_colour_around_the_point(kind):
    img = blank()
    draw_mark(img, kind, (60.0, 50.0))
    drawn = np.argwhere(img.any(axis=2))
    assert len(drawn) > 0
    # everything drawn lies within the mark's size of the point
    assert np.abs(drawn - [50, 60]).max() <= 7
    colours = {tuple(c) for c in img[img.any(axis=2)]}
    assert tuple(MARKS[kind].colour) in colours


def test_the_marks_differ_in_colour_or_shape():
    looks = {(m.colour, m.shape) for m in MARKS.values()}
    assert len(looks) == len(MARKS)
    assert len({m.label for m in MARKS.values()}) == len(MARKS)


def test_legend_sits_top_right_and_shows_each_kind_colour():
    img = np.full((120, 300, 3), 128, np.uint8)
    draw_legend(img, ("roi", "true_tip", "kalman"))
    changed = np.argwhere((img != 128).any(axis=2))
    assert changed[:, 1].min() > 150 and changed[:, 0].max() < 60  # top right only
    colours = {tuple(c) for c in img.reshape(-1, 3)}
    for kind in ("roi", "true_tip", "kalman"):
        assert tuple(MARKS[kind].colour) in colours


def test_env_render_and_localize_overlay_use_the_same_marks():
    import cv2
    import gymnasium as gym

    import needle_gym  # noqa: F401
    from needle_gym.commands.localize import draw_overlay as localize_overlay

    env = gym.make("NeedleInsert-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(25):
        env.step(np.array([1.0], np.float32))
    ep = env.unwrapped.episode
    rgb = env.render()
    est = ep.localization
    assert est.detected
    x, y = np.round(est.tip_px).astype(int)
    env_patch = rgb[y - 6 : y + 7, x - 6 : x + 7].reshape(-1, 3)
    bgr = localize_overlay(ep.frame, est, None)
    loc_patch = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)[y - 6 : y + 7, x - 6 : x + 7].reshape(-1, 3)
    cyan = np.array(MARKS["estimate"].colour)
    assert (env_patch == cyan).all(axis=1).any() and (loc_patch == cyan).all(axis=1).any()
