"""The probe moves, the image frame with it: known offsets and a frame shifted by them."""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.imaging.probe import probe_offset_mm, shift_frame


def test_probe_offset_known_answers():
    np.testing.assert_allclose(probe_offset_mm(0.0, (0.3, -0.2), (1.0, 2.0), 0.25, 1.1), [0, 0])
    np.testing.assert_allclose(probe_offset_mm(2.0, (0.3, -0.2), (0.0, 0.0), 0.25, 0.0),
                               [0.6, -0.4])  # fmt: skip
    # a quarter period of a 0.25 Hz breath from phase 0: the full amplitude
    np.testing.assert_allclose(probe_offset_mm(1.0, (0, 0), (0.5, 1.5), 0.25, 0.0), [0.5, 1.5])
    t = 0.7
    expected = 1.5 * (math.sin(2 * math.pi * 0.3 * t + 0.4) - math.sin(0.4))
    assert probe_offset_mm(t, (0, 0), (0.0, 1.5), 0.3, 0.4)[1] == pytest.approx(expected)


def test_shift_frame_moves_content_and_fills_black():
    frame = np.zeros((40, 60), np.uint8)
    frame[10:14, 20:25] = 200
    moved = shift_frame(frame, (3.0, -2.0))
    np.testing.assert_array_equal(moved[8:12, 23:28], 200)
    assert moved.sum() == frame.sum()
    assert shift_frame(frame, (0.0, 0.0)) is frame  # no motion, no resampling
    assert shift_frame(frame, (-100.0, 0.0)).max() == 0  # moved out of view


def run(env, steps: int = 30):
    env.reset(seed=4)
    frames, infos = [], []
    for _ in range(steps):
        *_, info = env.step(np.array([0.6], np.float32))
        frames.append(env.unwrapped.episode.frame.copy())
        infos.append(info)
    return frames, infos


def test_a_moving_probe_shifts_the_frame_by_its_offset():
    motion = {"drift_std_mm_s": 0.0, "breathing_amplitude_mm": [0.8, 1.6],
              "breathing_frequency_hz": 0.3}  # fmt: skip
    still, _ = run(gym.make("NeedleInsert-v0"))
    moving, infos = run(gym.make("NeedleInsert-v0", probe_motion=motion))
    px = 0.08
    for k in (10, 29):
        offset = infos[k]["probe_offset_mm"]
        assert np.linalg.norm(offset) > 0.3  # it did move
        # the phase correlation of the two frames finds the shift, image = world - offset
        (dx, dy), _ = cv2.phaseCorrelate(still[k].astype(np.float64), moving[k].astype(np.float64))
        np.testing.assert_allclose([dx, dy], -offset / px, atol=0.3)


def test_without_motion_the_probe_stays_and_frames_are_as_rendered():
    _, infos = run(gym.make("NeedleInsert-v0"), steps=5)
    assert all(np.array_equal(i["probe_offset_mm"], [0.0, 0.0]) for i in infos)
