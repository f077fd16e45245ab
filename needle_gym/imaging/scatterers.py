"""The scatterers the B-mode frame is made of: the medium's speckle, its lesion, a bead.

Stratified (one scatterer at a random place in each cell), with circular complex Gaussian
strengths; the lesion scales the medium's inside its disk; in a fluid a bright bead marks the
target instead. Used by :class:`needle_gym.imaging.renderer.UltrasoundRenderer`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from needle_gym.config import UltrasoundConfig


def medium_scatterers(
    us: UltrasoundConfig, target_mm: Sequence[float], px_mm: float, rng: np.random.Generator,
    box: tuple[float, float, float, float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The medium's scatterers over ``box`` (x0, x1, y0, y1), the lesion's scaled.

    Returns positions (N, 2), amplitudes, phases (float32) and the cells per row.
    """
    x0, x1, y0, y1 = box
    dens = us.scatterer_density_per_mm2
    if dens <= 0.0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.float32), 1
    # stratified: one scatterer at a random place in each cell (2:1 like the PSF), so the
    # speckle is fully developed at a few scatterers per resolution cell
    dy = math.sqrt(1.0 / (2.0 * dens))
    dx = 2.0 * dy
    nx, ny = int(math.ceil((x1 - x0) / dx)), int(math.ceil((y1 - y0) / dy))
    n = nx * ny
    # in place on one buffer: the cells' corners plus a uniform draw, row of cells by row
    pos = rng.random((2, n))  # the same stream as drawing x, then y
    pos.shape = (2, ny, nx)
    pos[0] += np.arange(nx)
    pos[1] += np.arange(ny)[:, None]
    pos[0] *= dx
    pos[0] += x0
    pos[1] *= dy
    pos[1] += y0
    pos = pos.reshape(2, n).T.copy()
    # circular complex Gaussian strengths (Rayleigh modulus, a phase of their own: each is an
    # unresolved cluster), on top of the round-trip phase 2ky. With one per cell this gives
    # exactly second-order Rayleigh statistics (<I^2>/<I>^2 = 2, Jakeman) at a few per
    # resolution cell; real Gaussian strengths would need ~10 per cell, too many to splat.
    phases = rng.uniform(0.0, 2.0 * math.pi, n).astype(np.float32)
    power = 10.0 ** (us.echogenicity_db / 10.0) * dx * dy / px_mm**2
    amp = rng.standard_exponential(n)
    amp *= power
    np.sqrt(amp, out=amp)
    if us.lesion_radius_mm > 0.0:
        # only the rows of cells the lesion reaches are tested
        r, (tx, ty) = us.lesion_radius_mm, target_mm
        c0 = max(0, int((ty - r - y0) // dy)) * nx
        c1 = max(c0, min(ny, int((ty + r - y0) // dy) + 1) * nx)
        near = pos[c0:c1]
        inside = np.hypot(near[:, 0] - tx, near[:, 1] - ty) <= r
        amp[c0:c1][inside] *= 10.0 ** (us.lesion_echogenicity_db / 20.0)
    return pos, amp, phases, nx

def bead_scatterers(
    us: UltrasoundConfig, target_mm: Sequence[float], px_mm: float, rng: np.random.Generator,
    box: tuple[float, float, float, float],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bright bead: a disk of ``lesion_radius_mm`` about the target, filled with
    scatterers (``bead_density_per_mm2``, stratified like the medium's) at
    ``bead_echogenicity_db`` (vs 0 dB tissue), ordered row of cells by row; only those
    inside ``box`` (the medium's scatterer area: a bead off the image is cut there).
    """
    r, (tx, ty) = us.lesion_radius_mm, target_mm
    dy = math.sqrt(1.0 / (2.0 * us.bead_density_per_mm2))
    dx = 2.0 * dy
    nx, ny = int(math.ceil(2.0 * r / dx)), int(math.ceil(2.0 * r / dy))
    jit = rng.random((2, ny, nx))
    x = tx - r + (np.arange(nx) + jit[0]) * dx
    y = ty - r + (np.arange(ny)[:, None] + jit[1]) * dy
    pos = np.stack([x.ravel(), y.ravel()], axis=1)
    phases = rng.uniform(0.0, 2.0 * math.pi, len(pos)).astype(np.float32)
    power = 10.0 ** (us.bead_echogenicity_db / 10.0) * dx * dy / px_mm**2
    amp = np.sqrt(rng.standard_exponential(len(pos)) * power)
    x0, x1, y0, y1 = box
    inside = (np.hypot(pos[:, 0] - tx, pos[:, 1] - ty) <= r) & (pos[:, 0] >= x0) & (
        pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)
    return pos[inside], amp[inside], phases[inside]
