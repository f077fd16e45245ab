"""Tissue motion: the supports move, the block follows, the target and the frames with it."""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest

import needle_gym  # noqa: F401
from needle_gym.config import GeometryConfig, TissueConfig, TissueMotionConfig, load_config
from needle_gym.physics.tissue import Tissue, boundary_motion

MOTION = TissueMotionConfig(amplitude_mm=(1.0, 3.0), frequency_hz=0.25, phase_deg=30.0)


def test_boundary_motion_starts_at_rest_spans_the_amplitude_and_its_velocity_is_the_derivative():
    g0, _ = boundary_motion(MOTION, 0.0)
    assert np.allclose(g0, 0.0)
    t = np.linspace(0.0, 4.0, 4001)  # one period of sin^2 at 0.25 Hz is 4 s
    g = np.array([boundary_motion(MOTION, ti)[0] for ti in t])
    assert np.allclose(g.max(axis=0) - g.min(axis=0), MOTION.amplitude_mm, rtol=1e-4)
    for ti in (0.3, 1.7, 3.1):
        h = 1e-6
        ahead, behind = boundary_motion(MOTION, ti + h)[0], boundary_motion(MOTION, ti - h)[0]
        numeric = (ahead - behind) / (2 * h)
        assert np.allclose(boundary_motion(MOTION, ti)[1], numeric, rtol=1e-5, atol=1e-8)


def _tissue(material: str = "elastic") -> Tissue:
    return Tissue(TissueConfig(material=material), GeometryConfig(), dt_s=0.05)


def test_a_slowly_moving_support_carries_the_block_rigidly():
    """0.25 Hz is far below the block's first mode (tens of Hz): quasi-static, and the static
    solution of a rigidly translated support is the same translation everywhere (K rigid = 0)."""
    tissue = _tissue()
    worst = 0.0
    for k in range(1, 121):
        g, g_dot = boundary_motion(MOTION, k * 0.05)
        tissue.step(None, boundary_mm=g, boundary_velocity_mm_s=g_dot)
        worst = max(worst, float(np.abs(tissue.u_mm - g).max()))
        assert np.allclose(tissue.u_mm[tissue.fixed], g)  # the supports are exactly there
    assert worst < 0.02 * max(MOTION.amplitude_mm)
    assert tissue.strain_energy_j < 1e-6
    assert np.allclose(tissue.target_mm, np.asarray(GeometryConfig().target_mm) + g, atol=0.05)


def test_a_fast_support_motion_deforms_the_block_and_lags():
    """Shaken at 5 Hz the block does not follow rigidly (it strains): the check above could
    fail."""
    tissue = _tissue()
    fast = TissueMotionConfig(amplitude_mm=(0.0, 1.0), frequency_hz=5.0)
    for k in range(1, 11):
        g, g_dot = boundary_motion(fast, k * 0.05)
        tissue.step(None, boundary_mm=g, boundary_velocity_mm_s=g_dot)
    assert tissue.strain_energy_j > 1e-7


def test_a_fluid_moves_with_its_container_as_a_whole():
    tissue = _tissue("fluid")
    tissue.step(None, boundary_mm=np.array([0.5, -1.0]), boundary_velocity_mm_s=np.zeros(2))
    assert np.allclose(tissue.u_mm, [0.5, -1.0])


def test_bad_boundary_values_are_refused():
    tissue = _tissue()
    with pytest.raises(ValueError, match="boundary"):
        tissue.step(None, boundary_mm=np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="boundary"):
        tissue.step(None, boundary_mm=np.zeros(3))


def test_motion_is_off_by_default_and_validated():
    assert not load_config().tissue_motion.moves
    with pytest.raises(ValueError, match="amplitude_mm"):
        load_config(tissue_motion={"amplitude_mm": [1.0, 99.0]})


def _frame_shift_px(a: np.ndarray, b: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    x, y, w, h = box
    pa, pb = (np.float32(f[y:y + h, x:x + w]) for f in (a, b))
    window = cv2.createHanningWindow((w, h), cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(pa, pb, window)
    return np.array([dx, dy])


@pytest.fixture(scope="module")
def moving_episode():
    """The needle held outside the tissue while the tissue breathes: frames at rest and moved."""
    env = gym.make("NeedleInsert-v0", tissue_motion={"amplitude_mm": [0.0, 2.4],
                                                     "frequency_range_hz": [0.25, 0.25]})
    _, info = env.reset(seed=3, options={"tissue_motion_phase_deg": 0.0, "misalignment": False})
    ep = env.unwrapped.episode
    first, target0 = ep.frame.copy(), np.array(info["true_target_mm"])
    for _ in range(40):  # 2 s: half a period of sin^2 at 0.25 Hz, the peak of the breath
        _, _, _, _, info = env.step(np.array([-1.0], np.float32))
    yield env, first, ep.frame.copy(), target0, np.array(info["true_target_mm"])
    env.close()


def test_the_target_moves_with_the_tissue(moving_episode):
    _env, _a, _b, target0, target1 = moving_episode
    assert np.allclose(target1 - target0, [0.0, 2.4], atol=0.1)


def test_the_frames_show_the_motion_inside_and_outside_the_mesh(moving_episode):
    """Speckle moves by the boundary's displacement around the target and far from the mesh
    (the anatomy moves with the supports): no seam for the localizer to take for a needle."""
    env, a, b, target0, _ = moving_episode
    px = env.unwrapped.base_config.geometry.pixel_mm
    expected = np.array([0.0, 2.4]) / px
    cx, cy = (target0 / px).astype(int)
    near = _frame_shift_px(a, b, (cx - 48, cy - 48, 96, 96))
    far_box = (10, 340, 128, 128)  # lower left, below the entry: outside the mesh
    far_mm = (np.array(far_box[:2]) + 64) * px
    assert not env.unwrapped.episode.sim.tissue.roi.contains(far_mm[None])[0]
    far = _frame_shift_px(a, b, far_box)
    assert np.allclose(near, expected, atol=3.0)
    assert np.allclose(far, expected, atol=1.0)
    assert math.hypot(*expected) > 25  # a shift the check can see
