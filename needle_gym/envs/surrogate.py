"""``sensing="surrogate"``: what the image loop delivers to the trackers, drawn from a fitted model.

No frame is rendered and no localizer runs. The renderer's geometry still says what the frame
would show of the needle (:class:`SurrogateState`: the deepest visible point, the tip in plane
or the plane crossing when misaligned, and how much shaft is visible); the model, fitted by
``needle-gym fit-surrogate`` on recorded image-loop frames
(:mod:`needle_gym.evaluation.surrogate_fit`), then draws per frame and medium:

- **detection**: a two-state Markov chain (detection after a detection, after a miss) whose
  probabilities depend on the visible shaft length (bins), whether the tip itself shows
  (``in_plane``), only a crossing (``crossing``), or nothing (``hidden``: a detection there is a
  false one);
- **tip error** of a detection, in the shaft's frame (along, across) around the visible point:
  a split Student-t per axis (the median, the tails' degrees of freedom, one scale for each
  side: along the shaft the tip is found past the end more often than short of it), correlated
  frame to frame (AR(1) of the fitted lag-1 coefficient; a second coefficient for a frame that
  did not change, tip and target still within :data:`STATIC_MM`: the image loop then sees the
  same frame and makes the same error), and, at the fitted rate, an outlier drawn from the
  recorded ones;
- **angle**: the shaft's direction plus a Gaussian of the fitted bias and spread;
- **target**: detected with the medium's fitted probability, its centre the truth plus a
  Gaussian of the fitted bias and spread, correlated frame to frame in the same way.

The Kalman filters, the latency and the faults run on these measurements exactly as on the image
loop's.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from needle_gym.config import config_dir, read_yaml
from needle_gym.envs.sensing import not_detected
from needle_gym.localization.types import LocalizationResult

CLASSES = ("in_plane", "crossing", "hidden")
STATIC_MM = 0.01  # tip and target moved less than this: the frame is the last one again


@dataclass(frozen=True)
class SurrogateState:
    """What physics says the frame would show (image frame, mm).

    Attributes:
        visible_tip_mm: The deepest visible point of the shaft, or None.
        true_tip_mm: The true tip.
        direction: The shaft's unit direction at the tip.
        visible_length_mm: Length of the visible shaft.
        tip_visible: Whether the visible part reaches the tip (in plane).
        angle_deg: The shaft's direction as an angle.
        target_mm: The true target (with the tip, it says whether the frame changed).
    """

    visible_tip_mm: np.ndarray | None
    true_tip_mm: np.ndarray
    direction: np.ndarray
    visible_length_mm: float
    tip_visible: bool
    angle_deg: float
    target_mm: np.ndarray | None = None

    @property
    def kind(self) -> str:
        """``in_plane``, ``crossing`` or ``hidden``."""
        if self.visible_tip_mm is None:
            return "hidden"
        return "in_plane" if self.tip_visible else "crossing"


@functools.cache
def _read_model(path: str) -> dict[str, Any]:
    return read_yaml(path)


def load_surrogate(name_or_path: str) -> dict[str, Any]:
    """The fitted model: ``configs/surrogate/<name>.yaml`` (shipped) or a YAML path.

    Raises:
        FileNotFoundError: no such model (the message says how to fit one).
    """
    path = Path(name_or_path) if name_or_path.endswith((".yaml", ".yml")) else \
        config_dir() / "surrogate" / f"{name_or_path}.yaml"  # fmt: skip
    if not path.is_file():
        raise FileNotFoundError(f"surrogate model {name_or_path!r} not found at {path}: fit one "
                                "with needle-gym fit-surrogate")  # fmt: skip
    return _read_model(str(path))


def _split(fit: dict[str, float], z: float) -> float:
    """A split Student-t value: the bias plus ``z`` times the scale of its side."""
    return fit["bias"] + z * (fit["scale_hi"] if z > 0 else fit["scale_lo"])


class SurrogateSensor:
    """Draws the tip and target measurements of one episode from the fitted model.

    Args:
        model: The fitted model (see :func:`load_surrogate`).
        medium: The episode's medium (a model fitted without it falls back to ``pooled``).
        rng: This episode's generator (every draw comes from it).
    """

    def __init__(self, model: dict[str, Any], medium: str, rng: np.random.Generator) -> None:
        media = model["media"]
        self.m = media.get(medium, media["pooled"])
        self.bins = np.asarray(model["length_bins_mm"], dtype=float)
        self._bin_list = self.bins.tolist()
        self.rng = rng
        self.detected_before = False
        self.z = np.zeros(2)  # the AR(1) state of the (along, across) error, in scale units
        self.z_target = np.zeros(2)
        self._last: tuple[float, ...] | None = None  # the last frame's true tip and target
        self.static = False  # nothing moved since the last frame: the same frame again
        # per kind, the degrees of freedom of (along, across): standard_t's array, made once
        self._df = {kind: np.array([self.m[kind]["along"]["df"], self.m[kind]["across"]["df"]],
                                   dtype=float) for kind in CLASSES if kind in self.m}  # fmt: skip
        target = self.m["target"]
        self._target_bias, self._target_std = (np.asarray(target["bias_mm"]),
                                               np.asarray(target["std_mm"]))  # fmt: skip

    def _p_detect(self, kind: str, length_mm: float) -> float:
        key = "p_detect_after_hit" if self.detected_before else "p_detect_after_miss"
        table = self.m[kind][key]
        if kind == "hidden":
            return float(table)
        # bisect_right is searchsorted(side="right") on the sorted bins, without numpy's
        # per-call overhead on one value (every frame)
        i = min(max(bisect.bisect_right(self._bin_list, length_mm) - 1, 0), len(table) - 1)
        return float(table[i])

    def tip(self, st: SurrogateState) -> LocalizationResult:
        """This frame's localizer result."""
        self._note_motion(st)
        kind = st.kind
        u_hit, u_out = self.rng.uniform(size=2)
        p = self.m[kind]
        noise = self.rng.standard_t(self._df[kind])  # drawn every frame: one stream whatever
        angle_noise = self.rng.standard_normal()
        hit = u_hit < self._p_detect(kind, st.visible_length_mm)
        self.detected_before = hit
        if not hit:
            return not_detected("surrogate: not detected")
        anchor = st.true_tip_mm if kind == "hidden" else st.visible_tip_mm
        rho = float(p.get("rho_static" if self.static else "rho", p.get("rho", 0.0)))
        self.z = rho * self.z + math.sqrt(max(0.0, 1.0 - rho * rho)) * noise
        along, across = (_split(p[k], z) for k, z in zip(("along", "across"), self.z, strict=True))
        outliers = p.get("outliers") or []
        if outliers and u_out < p.get("outlier_rate", 0.0):
            along, across = outliers[int(self.rng.integers(len(outliers)))]
        # anchor + along * direction + across * normal, normal = (-d_y, d_x): on floats
        (d_x, d_y), (a_x, a_y) = st.direction, anchor
        tip = np.array([a_x + along * d_x + across * -d_y, a_y + along * d_y + across * d_x])
        a = self.m["angle"]
        angle = st.angle_deg + a["bias"] + a["std"] * angle_noise
        return LocalizationResult(True, None, tip, float(angle), None, None, None, 1.0, "", {})

    def _note_motion(self, st: SurrogateState) -> None:
        """Whether the frame changed: the tip or the target moved by the fit's threshold."""
        target = (0.0, 0.0) if st.target_mm is None else st.target_mm
        now = (*st.true_tip_mm, *target)
        # every coordinate moved less than the threshold (a NaN is a move, as np.max has it)
        last = self._last
        self.static = last is not None and all(
            abs(x - y) < STATIC_MM for x, y in zip(now, last, strict=True))
        self._last = now

    def target(self, true_target_mm: np.ndarray) -> np.ndarray | None:
        """This frame's target detection centre (image mm), or None; its error correlated
        frame to frame like the tip's (fully, nearly, on a frame that did not change)."""
        t = self.m["target"]
        u, z = self.rng.uniform(), self.rng.standard_normal(2)
        rho = float(t.get("rho_static", 0.0) if self.static else t.get("rho", 0.0))
        self.z_target = rho * self.z_target + math.sqrt(max(0.0, 1.0 - rho * rho)) * z
        if u >= t["p_detect"]:
            return None
        return (np.asarray(true_target_mm, dtype=float) + self._target_bias
                + self._target_std * self.z_target)
