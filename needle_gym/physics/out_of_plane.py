"""Out-of-plane motion: seeded misalignment events between the needle and the image plane.

The needle's elevation offset (mm, z out of the image plane) and tilt (deg) are zero between
events and follow smooth ramps into and out of each event. Used by
:class:`needle_gym.physics.needle.InsertionSim` (and re-exported there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from needle_gym.config import OutOfPlaneConfig


def _smoothstep(u: float) -> float:
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class OutOfPlaneEvent:
    """One misalignment: its onset and total duration (s), peak offset (mm) and tilt (deg)."""

    onset_s: float
    duration_s: float
    offset_mm: float
    tilt_deg: float
    ramp_s: float

    @property
    def end_s(self) -> float:
        return self.onset_s + self.duration_s

    def envelope(self, t_s: float) -> float:
        """0 outside the event, smooth (C1) ramps of ``ramp_s`` up and down, 1 in between."""
        if not self.onset_s <= t_s < self.end_s:
            return 0.0
        ramp = min(self.ramp_s, self.duration_s / 2.0)
        if ramp <= 0.0:
            return 1.0
        return min(_smoothstep((t_s - self.onset_s) / ramp), _smoothstep((self.end_s - t_s) / ramp))


class OutOfPlaneProcess:
    """Seeded misalignment of the needle against the image plane.

    Events arrive as a Poisson process (``event_rate_per_s``; the waiting time counts from the end
    of the previous event, so events never overlap). Each has a duration drawn uniformly from
    ``duration_range_s``, an elevation offset and a tilt drawn uniformly from their ranges with
    independent random signs, and smooth ramps of ``ramp_s`` (halved if the event is shorter).
    Between events the needle lies in the plane (offset 0, tilt 0).

    Args:
        cfg: the out-of-plane configuration.
        dt_s: the time step of :meth:`step`.
        rng: the generator every draw comes from.
    """

    def __init__(self, cfg: OutOfPlaneConfig, dt_s: float, rng: np.random.Generator) -> None:
        self.cfg, self.dt_s = cfg, float(dt_s)
        self.reset(rng)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Back to t = 0, aligned; optionally with a new generator."""
        if rng is not None:
            self.rng = rng
        self.time_s = 0.0
        self.events: list[OutOfPlaneEvent] = []
        self._event: OutOfPlaneEvent | None = None
        self._next_onset_s = self._gap_s()
        self.offset_mm, self.tilt_deg, self.misaligned = 0.0, 0.0, False

    def _gap_s(self) -> float:
        rate = self.cfg.event_rate_per_s
        return math.inf if rate <= 0 else float(self.rng.exponential(1.0 / rate))

    def _sign(self) -> float:
        return 1.0 if self.rng.random() < 0.5 else -1.0

    def _draw(self, onset_s: float) -> OutOfPlaneEvent:
        c = self.cfg
        return OutOfPlaneEvent(
            onset_s=onset_s,
            duration_s=float(self.rng.uniform(*c.duration_range_s)),
            offset_mm=self._sign() * float(self.rng.uniform(*c.offset_range_mm)),
            tilt_deg=self._sign() * float(self.rng.uniform(*c.tilt_range_deg)),
            ramp_s=c.ramp_s,
        )

    def step(self) -> tuple[float, float]:
        """Advance ``dt_s``; returns ``(offset_mm, tilt_deg)`` at the new time."""
        self.time_s += self.dt_s
        t = self.time_s
        if self._event is not None and t >= self._event.end_s:
            self._event = None
        while self._event is None and self._next_onset_s <= t:
            ev = self._draw(self._next_onset_s)
            self.events.append(ev)
            self._next_onset_s = ev.end_s + self._gap_s()
            if t < ev.end_s:
                self._event = ev
        e = 0.0 if self._event is None else self._event.envelope(t)
        ev = self._event
        self.offset_mm = e * ev.offset_mm if ev is not None else 0.0
        self.tilt_deg = e * ev.tilt_deg if ev is not None else 0.0
        self.misaligned = e > 0.0
        return self.offset_mm, self.tilt_deg
