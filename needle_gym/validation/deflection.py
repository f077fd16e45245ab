"""Bevel-tip deflection against depth, per medium, measured on the simulator.

The needle is inserted at a constant speed in each medium (misalignment off) and the true tip's
distance from the planned axis is read at every step: the lateral drift the insertion axis
cannot correct. The kinematic model (Webster et al., IJRR 2006) makes it
``(1 - cos(s / R)) R ~ s^2 / (2 R)`` at depth ``s`` for the medium's radius ``R``
(``1 / needle.bevel_curvature_per_m``). The figure draws it against the published anchors:

- the 500-800 mm radii reported for stiffer needles in phantoms;
- about a millimetre of drift over a few centimetres for a 22 G needle in soft gel, what the
  stiff end of those radii gives (``40**2 / (2 * 800)`` = 1.0 mm at 40 mm deep);
- what the task still reaches: a target up to 0.4 mm off the axis, 15-28 mm deep, within the
  1 mm tolerance leaves 0.6 mm for the drift away from it.

Write ``docs/tip_deflection.png`` with::

    python -c "from needle_gym.validation.deflection import *; \
plot_tip_deflection(tip_deflection(), 'docs/tip_deflection.png')"
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from needle_gym.config import MEDIA, load_config
from needle_gym.io import atomic_savefig
from needle_gym.physics.needle import InsertionSim

ANCHOR_RADII_MM = (500.0, 800.0)  # stiffer needles in phantoms: the stiff end of the range
ANCHOR_SOFT_GEL = (20.0, 40.0, 1.0)  # "about 1 mm over a few cm" (depths 2-4 cm, drift mm)


@dataclass(frozen=True)
class Deflection:
    """One medium's measured drift: the tip's distance from the planned axis against depth."""

    medium: str
    radius_mm: float  # inf for a straight needle
    depth_mm: np.ndarray
    drift_mm: np.ndarray

    def at(self, depth_mm: float) -> float:
        """The drift (mm) at a depth, interpolated between the measured steps."""
        return float(np.interp(depth_mm, self.depth_mm, self.drift_mm))

    def model_mm(self, depth_mm: np.ndarray | float) -> np.ndarray:
        """The first-order model ``s^2 / (2 R)`` (0 for a straight needle)."""
        s = np.maximum(np.asarray(depth_mm, dtype=float), 0.0)
        return s**2 / (2.0 * self.radius_mm)


def tip_deflection(
    media: Sequence[str] = MEDIA, to_depth_mm: float = 40.0, speed_mm_s: float = 5.0,
    seed: int = 0,
) -> dict[str, Deflection]:
    """Insert to ``to_depth_mm`` in each medium and measure the tip's drift from the axis.

    Args:
        media: the media presets to measure.
        to_depth_mm: the deepest depth (mm).
        speed_mm_s: the commanded insertion speed.
        seed: the physics seed (it draws the bevel's side; the drift's size does not depend on
            it).

    Returns:
        One :class:`Deflection` per medium, starting at depth 0.
    """
    out = {}
    for medium in media:
        cfg = load_config(medium=medium, out_of_plane={"event_rate_per_s": 0.0})
        sim = InsertionSim(cfg, np.random.default_rng(seed))
        normal = np.array([-sim.direction[1], sim.direction[0]])
        depth, drift = [0.0], [0.0]
        max_steps = int(4 * to_depth_mm / speed_mm_s / cfg.dt_s) + 100
        while sim.depth_mm < to_depth_mm and len(depth) < max_steps:
            state = sim.step(speed_mm_s, "velocity")
            depth.append(state.depth_mm)
            drift.append(abs(float((state.tip_mm - sim.entry_mm) @ normal)))
        k = cfg.needle.bevel_curvature_per_m * 1e-3
        out[medium] = Deflection(medium, 1.0 / k if k > 0 else math.inf, np.array(depth),
                                 np.array(drift))
    return out


def deflection_table(
    results: Mapping[str, Deflection], depths_mm: Sequence[float] = (20.0, 30.0)
) -> dict[str, dict[str, float]]:
    """Per medium: its radius (mm, inf when straight) and the drift (mm) at each depth."""
    return {
        m: {"radius_mm": d.radius_mm, **{f"drift_{s:g}mm": d.at(s) for s in depths_mm}}
        for m, d in results.items()
    }


def plot_tip_deflection(results: Mapping[str, Deflection], path: str | os.PathLike[str]) -> None:
    """Lateral drift against depth, one line per medium, with the published anchors."""
    from matplotlib.figure import Figure  # loaded only to plot

    fig = Figure(figsize=(8, 5))
    ax = fig.subplots()
    s = np.linspace(0.0, 40.0, 201)
    r_lo, r_hi = ANCHOR_RADII_MM
    ax.fill_between(s, s**2 / (2 * r_hi), s**2 / (2 * r_lo), color="tab:grey", alpha=0.25,
                    label=f"R = {r_lo:.0f}-{r_hi:.0f} mm (stiffer needles in phantoms)")
    d0, d1, y = ANCHOR_SOFT_GEL
    ax.errorbar([(d0 + d1) / 2], [y], xerr=[(d1 - d0) / 2], fmt="kD", capsize=4,
                label="~1 mm over a few cm, 22 G in soft gel")
    ax.fill_between([15.0, 28.0], 0.0, 0.6, color="tab:green", alpha=0.12,
                    label="task reach: 1 mm tolerance - 0.4 mm target offset")
    for medium, d in results.items():
        radius = "straight" if math.isinf(d.radius_mm) else f"R = {d.radius_mm:.0f} mm"
        ax.plot(d.depth_mm, d.drift_mm, lw=2 if math.isfinite(d.radius_mm) else 1,
                ls="-" if math.isfinite(d.radius_mm) else "--", label=f"{medium} ({radius})")
    ax.set_xlim(0.0, 40.0)
    ax.set_ylim(0.0, 1.7)
    ax.set_xlabel("insertion depth, arc length (mm)")
    ax.set_ylabel("lateral drift from the planned axis (mm)")
    ax.set_title("Bevel-tip deflection of the default 22 G needle (Webster et al. 2006 model)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    atomic_savefig(fig, path, dpi=100)
