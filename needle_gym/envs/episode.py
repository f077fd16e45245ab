"""One episode of needle insertion: the stages wired together, the task's state, the truth.

Kept apart from :mod:`needle_gym.envs.needle_insert` so that the loop can be driven without
Gymnasium. An :class:`Episode` owns the physics (:class:`InsertionSim`), the
renderer, the localizer and the Kalman tracker, each with its own random stream.
"""

from __future__ import annotations

import dataclasses
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.config import MEDIA, SimConfig
from needle_gym.envs.observation import MAX_FRAMES_SINCE, OBS_HIGH, OBS_LOW
from needle_gym.geometry import axis_direction, insertion_roi
from needle_gym.imaging.renderer import UltrasoundRenderer
from needle_gym.localization.localizer import Localizer
from needle_gym.localization.tracking import KalmanTracker
from needle_gym.physics.needle import InsertionSim, NeedleForces


class StageTimes(Mapping[str, float]):
    """Wall-clock milliseconds per stage for one step (``info["stage_ms"]``).

    Timings are measurements of the machine, not state of the simulation: two runs with the
    same seed and actions have equal infos even though their timings differ, so equality
    compares the stages timed, not the milliseconds.
    """

    def __init__(self, ms: Mapping[str, float]) -> None:
        self._ms = dict(ms)

    def __getitem__(self, key: str) -> float:
        return self._ms[key]

    def __iter__(self):
        return iter(self._ms)

    def __len__(self) -> int:
        return len(self._ms)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, StageTimes) and self._ms.keys() == other._ms.keys()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"StageTimes({self._ms!r})"


@dataclass(frozen=True)
class EpisodeParams:
    """What :meth:`NeedleInsertEnv.reset` draws; any of it can be fixed through ``options``."""

    medium: str
    youngs_modulus_kpa: float
    poisson_ratio: float
    target_depth_mm: float
    target_lateral_mm: float
    lesion_radius_mm: float
    insertion_angle_deg: float
    misalignment: bool = True


OPTION_KEYS = tuple(f.name for f in dataclasses.fields(EpisodeParams))
FORCE_FIELDS = tuple(f.name for f in dataclasses.fields(NeedleForces))  # info["forces_n"]


def draw_params(
    config_for: Callable[[str], SimConfig],
    base: SimConfig,
    rng: np.random.Generator,
    options: Mapping[str, Any] | None = None,
) -> tuple[EpisodeParams, SimConfig]:
    """Draw an episode's parameters from the configured ranges; ``options`` fix some of them.

    Every random number is drawn whatever the options, in a fixed order, so that fixing one
    parameter leaves the others' draws unchanged. Returns the parameters and the episode's
    validated config.
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise ValueError(f"unknown reset option {unknown[0]!r}; allowed: {', '.join(OPTION_KEYS)}")
    env = base.env
    drawn = {
        "medium": str(rng.choice(MEDIA)) if env.randomize_medium else base.medium,
        "modulus_scale": rng.uniform(*env.modulus_scale_range),
        "poisson_ratio": rng.uniform(*env.poisson_range),
        "target_depth_mm": rng.uniform(*env.target_depth_range_mm),
        "target_lateral_mm": rng.uniform(*env.target_lateral_range_mm),
        "lesion_radius_mm": rng.uniform(*env.lesion_radius_range_mm),
        "insertion_angle_deg": rng.uniform(*env.insertion_angle_range_deg),
    }
    medium = options.get("medium", drawn["medium"])
    cfg = config_for(medium)
    e_kpa = float(np.clip(cfg.tissue.youngs_modulus_kpa * drawn.pop("modulus_scale"), 1.0, 500.0))
    values = {**drawn, "medium": medium, "youngs_modulus_kpa": e_kpa, "misalignment": True}
    values.update(options)
    params = EpisodeParams(**values)
    return params, episode_config(cfg, params)


def episode_config(cfg: SimConfig, p: EpisodeParams) -> SimConfig:
    """The config of one episode: the drawn tissue, geometry, lesion and misalignment."""
    angle = p.insertion_angle_deg
    entry = np.asarray(cfg.geometry.entry_mm, dtype=float)
    if angle > 90.0:  # enter from the right-hand side, mirrored
        width_mm = (cfg.geometry.image_width_px - 1) * cfg.geometry.pixel_mm
        entry = np.array([width_mm - entry[0], entry[1]])
    u = axis_direction(angle)
    normal = np.array([-u[1], u[0]])
    target = entry + p.target_depth_mm * u + p.target_lateral_mm * normal
    oop = {} if p.misalignment else {"event_rate_per_s": 0.0}
    return cfg.replace(
        tissue={"youngs_modulus_kpa": p.youngs_modulus_kpa, "poisson_ratio": p.poisson_ratio},
        geometry={
            "insertion_angle_deg": angle,
            "entry_mm": entry.tolist(),
            "target_mm": target.tolist(),
        },
        ultrasound={"lesion_radius_mm": p.lesion_radius_mm},
        out_of_plane=oop,
    )


class Episode:
    """The stages of one episode and the task's bookkeeping."""

    def __init__(self, cfg: SimConfig, params: EpisodeParams, seed: np.random.SeedSequence):
        physics_seq, speckle_seq, noise_seq = seed.spawn(3)
        self.cfg, self.params = cfg, params
        self.sim = InsertionSim(cfg, np.random.default_rng(physics_seq))
        self.renderer = UltrasoundRenderer(cfg, np.random.default_rng(speckle_seq))
        # only the scatterers inside the mesh ever move: interpolate and render just those
        self._movable, embedding = self.sim.tissue.embed_inside(self.renderer.scatterers_rest_mm)
        self._w_movable = embedding.W
        self._rest_movable = embedding.rest_mm
        self.noise_rng = np.random.default_rng(noise_seq)
        self.localizer = Localizer(
            cfg.localizer,
            pixel_mm=cfg.geometry.pixel_mm,
            reference_angle_deg=params.insertion_angle_deg,
        )
        self.tracker = KalmanTracker(cfg.tracker, cfg.dt_s)
        self._target_mm: np.ndarray | None = None  # see true_target_mm
        self.entry_mm = np.asarray(cfg.geometry.entry_mm, dtype=float)
        self.tracker.reset(initial_mm=self.entry_mm)
        self.axis = axis_direction(params.insertion_angle_deg)
        self.roi = insertion_roi(cfg.geometry)
        self.state = None  # InsertionState of the last physics step
        self.time_s = 0.0
        self.phase = "insert"
        self.dwell_steps = 0
        self.success = False
        self.failure: str | None = None
        self.last_action = 0.0
        self.action_change = 0.0
        self.frames_since = MAX_FRAMES_SINCE
        self.progress_mm = 0.0
        self._last_distance = self._goal_distance()
        self.stage_ms: dict[str, float] = {}
        self._seen: deque[dict[str, Any]] = deque()
        self.frame = None
        self.truth = None
        self.localization = None
        self.estimate = None

    # ----------------------------------------------------------------------------- truth

    @property
    def true_tip_mm(self) -> np.ndarray:
        return self.entry_mm + self.depth_mm * self.axis

    @property
    def depth_mm(self) -> float:
        return 0.0 if self.state is None else float(self.state.depth_mm)

    @property
    def true_target_mm(self) -> np.ndarray:
        """The moving target (read-only; interpolated once per physics step, read many times)."""
        if self._target_mm is None:
            self._target_mm = np.asarray(self.sim.tissue.target_mm, dtype=float)
            self._target_mm.flags.writeable = False
        return self._target_mm

    @property
    def overshoot_mm(self) -> float:
        """How far the tip is past the target along the axis (negative: short of it)."""
        return float((self.true_tip_mm - self.true_target_mm) @ self.axis)

    @property
    def excess_force_n(self) -> float:
        """Needle force beyond half of the tissue's limit (the reward's comfort band)."""
        if self.state is None:
            return 0.0
        return abs(self.state.forces.applied_n) - 0.5 * self.cfg.tissue.max_force_n

    def _goal_distance(self) -> float:
        goal = self.true_target_mm if self.phase == "insert" else self.entry_mm
        return float(np.linalg.norm(self.true_tip_mm - goal))

    # ----------------------------------------------------------------------------- stepping

    def apply_action(self, action: float) -> None:
        """Scale the action, step the physics, and update the task's state."""
        t0 = time.perf_counter()
        mode = self.cfg.env.control_mode
        needle = self.cfg.needle
        limit = needle.max_speed_mm_s if mode == "velocity" else needle.max_force_n
        self.state = self.sim.step(action * limit, mode)
        self._target_mm = None  # the tissue moved
        self.stage_ms = {"physics": (time.perf_counter() - t0) * 1e3}
        self.time_s = float(self.state.time_s)
        self.action_change, self.last_action = action - self.last_action, action
        self._update_task()

    def _update_task(self) -> None:
        env = self.cfg.env
        distance = self._goal_distance()
        self.progress_mm, self._last_distance = self._last_distance - distance, distance
        if abs(self.state.forces.applied_n) > self.cfg.tissue.max_force_n:
            self.failure = "force_limit"
        elif self.overshoot_mm > env.overshoot_limit_mm:
            self.failure = "overshoot"
        elif self.depth_mm > self.roi.length_mm:
            self.failure = "left_roi"
        dwell_needed = max(1, round(env.dwell_s / self.cfg.dt_s))
        if self.phase == "insert":
            near = float(np.linalg.norm(self.true_tip_mm - self.true_target_mm)) <= env.tolerance_mm
            self.dwell_steps = self.dwell_steps + 1 if near else 0
            if self.dwell_steps >= dwell_needed:
                if env.task == "reach":
                    self.success = True
                else:
                    self.phase = "retract"
                    self._last_distance = self._goal_distance()
        elif self.depth_mm <= env.tolerance_mm:  # back at the entry
            self.success = True
        if self.failure is not None:
            self.success = False

    def observe_frame(self) -> None:
        """Render, localize and track the current frame; queue what the image tells."""
        t0 = time.perf_counter()
        moving = self._rest_movable + self._w_movable @ self.sim.tissue.u_mm
        shaft = self.sim.shaft()
        self.frame, self.truth = self.renderer.render(moving, shaft, movable=self._movable)
        t1 = time.perf_counter()
        # the previous detection narrows the fast mode's search (it falls back to the full frame)
        last = self.localization
        prior = last if last is not None and last.detected else None
        self.localization = self.localizer.localize(self.frame, prior=prior)
        t2 = time.perf_counter()
        measured = self.localization.tip_mm if self.localization.detected else None
        self.estimate = self.tracker.step(measured, self._velocity_input())
        t3 = time.perf_counter()
        self.stage_ms.update(
            {"render": (t1 - t0) * 1e3, "localize": (t2 - t1) * 1e3, "track": (t3 - t2) * 1e3}
        )
        detected = self.localization.detected
        self.frames_since = 0 if detected else min(MAX_FRAMES_SINCE, self.frames_since + 1)
        self._seen.append({"vision": self._vision_entries(), "image": self.frame[:, :, None]})
        while len(self._seen) > self.cfg.env.latency_frames + 1:
            self._seen.popleft()

    def _velocity_input(self) -> np.ndarray | None:
        """The robot's own tip velocity: encoder speed along the planned axis (rigid needle)."""
        if not self.cfg.tracker.robot_velocity_input:
            return None
        speed = 0.0 if self.state is None else float(self.state.speed_mm_s)
        return speed * self.axis

    def _vision_entries(self) -> list[float]:
        """The observation entries that come from the image (they arrive with the latency)."""
        seen_target = self.true_target_mm + self.noise_rng.normal(
            0.0, self.cfg.env.target_noise_mm, 2
        )
        loc = self.localization
        angle = loc.angle_deg if loc.detected else self.params.insertion_angle_deg
        return [
            *self.estimate.position_mm,
            *self.estimate.velocity_mm_s,
            *seen_target,
            float(loc.detected),
            float(self.frames_since),
            float(angle),
        ]

    def observation(self, keys: tuple[str, ...] = ("state", "image")) -> dict[str, np.ndarray]:
        """The state vector and/or the frame (``keys``) as the agent sees them now.

        What comes from the image is ``latency_frames`` old (the oldest queued frame, the
        first one repeated at the start); the encoder's depth and speed are current.
        """
        delayed = self._seen[0]
        v = delayed["vision"]
        speed = 0.0 if self.state is None else float(self.state.speed_mm_s)
        encoder = [self.depth_mm, speed]
        vec = np.array([*v[:6], *encoder, *v[6:], float(self.phase == "retract")])
        vec = np.nan_to_num(vec, nan=0.0, posinf=0.0, neginf=0.0)  # belt and braces
        seen = {"state": np.clip(vec, OBS_LOW, OBS_HIGH).astype(np.float32)}
        if "image" in keys:  # a copy of the frame only for those who look at it
            seen["image"] = delayed["image"].copy()
        return seen

    # ----------------------------------------------------------------------------- reporting

    def info(self) -> dict[str, Any]:
        """Ground truth and diagnostics (not seen by the agent)."""
        loc, est, s = self.localization, self.estimate, self.state
        kalman_mm = np.asarray(est.position_mm, dtype=float)
        forces = {} if s is None else {k: getattr(s.forces, k) for k in FORCE_FIELDS}
        return {
            "time_s": self.time_s,
            "true_tip_mm": self.true_tip_mm,
            "true_target_mm": self.true_target_mm,
            "target_shift_mm": float(self.sim.tissue.target_shift_mm),
            "tip_error_mm": float(np.linalg.norm(self.true_tip_mm - self.true_target_mm)),
            "localizer": {
                "detected": bool(loc.detected),
                "tip_mm": None if loc.tip_mm is None else np.asarray(loc.tip_mm),
                "angle_deg": loc.angle_deg,
                "confidence": float(loc.confidence),
                "reason": loc.reason,
            },
            "kalman_tip_mm": kalman_mm,
            "kalman_error_mm": float(np.linalg.norm(kalman_mm - self.true_tip_mm)),
            "detected": bool(loc.detected),
            "misaligned": bool(self.truth.misaligned),
            "forces_n": forces,
            "depth_mm": self.depth_mm,
            "speed_mm_s": 0.0 if s is None else float(s.speed_mm_s),
            "phase": self.phase,
            "is_success": bool(self.success),
            "failure": self.failure,
            "stage_ms": StageTimes(self.stage_ms),
        }

    def overlay_data(self) -> dict[str, Any]:
        """What :func:`needle_gym.envs.overlay.draw_overlay` needs for the paper's Fig. 3 view."""
        return {
            "frame": self.frame,
            "pixel_mm": self.cfg.geometry.pixel_mm,
            "roi_corners_mm": self.roi.corners_mm(),
            "true_tip_mm": self.true_tip_mm,
            "estimate": self.localization,
            "kalman_mm": np.asarray(self.estimate.position_mm),
            "target_mm": self.true_target_mm,
            "lesion_radius_mm": self.params.lesion_radius_mm,
            "misaligned": bool(self.truth.misaligned),
            "mesh_nodes_mm": self.sim.tissue.node_positions_mm,
            "mesh_triangles": self.sim.tissue.triangles,
            "entry_mm": self.entry_mm,
        }

