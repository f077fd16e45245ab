"""One episode of needle insertion: simulation and sensing, and the truth they leave.

An :class:`Episode` owns the physics (:class:`InsertionSim`), the renderer, the localizer and
the Kalman tracker, each with its own random stream, and queues what the image tells for the
latency. It neither judges (:mod:`needle_gym.envs.task`) nor assembles the observation
(:mod:`needle_gym.envs.observation`); it can be driven without Gymnasium. The reset
distributions (:func:`draw_params`) are here too.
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
from needle_gym.envs.observation import MAX_FRAMES_SINCE, image_observation, image_shape
from needle_gym.envs.sensing import (
    FALSE_DETECTION,
    false_detection,
    not_detected,
    oracle_detection,
)
from needle_gym.envs.surrogate import SurrogateSensor, SurrogateState, load_surrogate
from needle_gym.geometry import (
    angle_of,
    axis_direction,
    insertion_roi,
    rigid_transform,
    vector_norm,
)
from needle_gym.imaging.probe import probe_offset_mm, shift_frame
from needle_gym.imaging.renderer import UltrasoundRenderer
from needle_gym.localization.localizer import Localizer
from needle_gym.localization.plugins import LocalizerPrior, make_localizer
from needle_gym.localization.target import TargetDetector, TargetTracker
from needle_gym.localization.tracking import KalmanTracker
from needle_gym.localization.types import LocalizationResult
from needle_gym.physics.needle import InsertionSim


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
    # the robot-to-image calibration's error (see CalibrationConfig): image x, y and rotation
    calibration_offset_mm: tuple[float, float] = (0.0, 0.0)
    calibration_rotation_deg: float = 0.0
    # the probe's motion (see ProbeMotionConfig): its drift velocity and breathing phase
    probe_drift_mm_s: tuple[float, float] = (0.0, 0.0)
    probe_phase_rad: float = 0.0
    # the tissue's motion (see TissueMotionConfig): its frequency and phase
    tissue_motion_frequency_hz: float = 0.25
    tissue_motion_phase_deg: float = 0.0
    # frames between capture and observation (env.latency_frames + [0, latency_spread_frames])
    latency_frames: int = 1


OPTION_KEYS = tuple(f.name for f in dataclasses.fields(EpisodeParams))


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
    # drawn after the parameters above, in this order: the order of the draws fixes what a
    # seed gives, so a new draw goes last and leaves every earlier parameter of each seed alone
    calibration_z = rng.standard_normal(3)
    drift_z, phase = rng.standard_normal(2), rng.uniform(0.0, 2.0 * np.pi)
    motion_u, motion_phase, latency_u = rng.uniform(size=3)
    medium = options.get("medium", drawn["medium"])
    cfg = config_for(medium)
    f_lo, f_hi = cfg.tissue_motion.frequency_range_hz
    latency = cfg.env.latency_frames + int(latency_u * (cfg.env.latency_spread_frames + 1))
    e_kpa = float(np.clip(cfg.tissue.youngs_modulus_kpa * drawn.pop("modulus_scale"), 1.0, 500.0))
    cal, probe = cfg.calibration, cfg.probe_motion
    dx, dy, rot = calibration_z * (cal.lateral_std_mm, cal.axial_std_mm, cal.rotation_std_deg)
    values = {**drawn, "medium": medium, "youngs_modulus_kpa": e_kpa, "misalignment": True,
              "calibration_offset_mm": (float(dx), float(dy)),
              "calibration_rotation_deg": float(rot),
              "probe_drift_mm_s": tuple(float(v) for v in drift_z * probe.drift_std_mm_s),
              "probe_phase_rad": float(phase),
              "tissue_motion_frequency_hz": float(f_lo + motion_u * (f_hi - f_lo)),
              "tissue_motion_phase_deg": float(360.0 * motion_phase - 180.0),
              "latency_frames": latency}  # fmt: skip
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
        tissue_motion={"frequency_hz": p.tissue_motion_frequency_hz,
                       "phase_deg": p.tissue_motion_phase_deg},
        env={"latency_frames": p.latency_frames},
    )


class Episode:
    """The stages of one episode: physics, frame, localizer, tracker, and the latency queue."""

    def __init__(self, cfg: SimConfig, params: EpisodeParams, seed: np.random.SeedSequence,
                 localizer: Any = None) -> None:
        """``localizer``: a ready plug-in (see :mod:`needle_gym.localization.plugins`) that
        localizes the frames; None: the one ``cfg.localizer.name`` names."""
        # a fourth child leaves the first three as they were: faults are an addition; a fifth
        # (false detections) leaves the first four as they were
        physics_seq, speckle_seq, noise_seq, fault_seq, outlier_seq = seed.spawn(5)
        self.fault_rng = np.random.default_rng(fault_seq)
        # a frame's loss and its localizer's miss, the probabilities its two draws are held to
        self._fault_probs = (float(cfg.env.frame_drop_prob), float(cfg.env.localizer_miss_prob))
        self.outlier_rng = np.random.default_rng(outlier_seq)
        self.cfg, self.params = cfg, params
        self.sim = InsertionSim(cfg, np.random.default_rng(physics_seq))
        self._speckle_seq = speckle_seq
        self.renderer: UltrasoundRenderer | None = None
        self._embedded = False  # the speckle embedded in the mesh (see _build_renderer)
        self.images = cfg.env.sensing == "image"  # else no frame is made (unless rendered)
        self.surrogate = None
        if self.images:
            self._build_renderer()
        elif cfg.env.sensing == "surrogate":  # its measurements start from the frame's geometry
            self.renderer = UltrasoundRenderer.geometry_only(cfg)
            model = load_surrogate(cfg.env.surrogate_model)
            rng = np.random.default_rng(fault_seq.spawn(1)[0])
            self.surrogate = SurrogateSensor(model, params.medium, rng)
        self.noise_rng = np.random.default_rng(noise_seq)
        self._target_mm: np.ndarray | None = None  # see true_target_mm
        self.entry_mm = np.asarray(cfg.geometry.entry_mm, dtype=float)
        self.axis = axis_direction(params.insertion_angle_deg)
        # What the robot believes, in the image frame: its entry point and planned axis mapped
        # through its calibration, which is off by the drawn error. The localizer's planned
        # angle and the tracker's encoder input come through it, as on a real robot.
        rotation = params.calibration_rotation_deg
        self.planned_entry_mm = rigid_transform(self.entry_mm, rotation,
                                                params.calibration_offset_mm)  # fmt: skip
        self.planned_angle_deg = params.insertion_angle_deg + rotation
        self.planned_axis = axis_direction(self.planned_angle_deg)
        name = cfg.localizer.name
        self.localizer = Localizer(
            cfg.localizer,
            pixel_mm=cfg.geometry.pixel_mm,
            reference_angle_deg=self.planned_angle_deg,
            mode=name if name in ("fast", "faithful") else None,
            probe_side="top",  # the renderer's probe: at the top of every frame
        )
        # a plug-in (hough, module:Class, an object) localizes the frames instead, guarded
        builtin = name in ("gabor", "fast", "faithful", "oracle", "surrogate")
        self.plugin = localizer if localizer is not None or builtin else make_localizer(
            name, cfg.localizer)  # fmt: skip
        self.tracker = KalmanTracker(cfg.tracker, cfg.dt_s)
        # the robot's entry is known only through its calibration: the tracker starts that unsure
        cal = cfg.calibration
        start_std = np.maximum(cfg.tracker.measurement_std_mm,
                               (cal.lateral_std_mm, cal.axial_std_mm))  # fmt: skip
        self.tracker.reset(initial_mm=self.planned_entry_mm, initial_std_mm=start_std)
        # the target: marked in the first image at planning (with target_noise_mm), then found
        # frame by frame by the detector and tracked (or, with target_sensing=truth, the truth)
        self.target_detector = TargetDetector.for_config(cfg)
        self.target_tracker = TargetTracker(cfg.target_detector, cfg.dt_s)
        self.target_tracker.reset(initial_mm=self._noisy(self.true_target_mm))
        self.target_detection = None
        self.target_covered = False  # the needle lay on the tracked target this frame
        self.roi = insertion_roi(cfg.geometry)
        self.state = None  # InsertionState of the last physics step
        self.time_s = 0.0
        self.frames_since = MAX_FRAMES_SINCE
        self.stage_ms: dict[str, float] = {}
        self._seen: deque[tuple[dict[str, float], np.ndarray | None]] = deque()
        frame_shape = (cfg.geometry.image_height_px, cfg.geometry.image_width_px)
        self._image_shape = image_shape(frame_shape, cfg.env.image_obs_size_px)
        self._shows_image = cfg.env.obs_mode != "state"
        self.frame = None
        self.tip_measured = False
        self.probe_offset_mm = np.zeros(2)  # the image frame against the world (reset's)
        self.truth = None
        self.misaligned = False
        self.visible: dict[str, Any] = {"tip_mm": None, "length_mm": 0.0, "reaches_tip": False}
        self.target_measured_mm: np.ndarray | None = None
        self.localization = None
        self.estimate = None
        self.tip_gated = False

    def _build_renderer(self) -> None:
        self.renderer = UltrasoundRenderer(self.cfg, np.random.default_rng(self._speckle_seq))
        # only the scatterers inside the mesh ever move: interpolate and render just those
        self._movable, embedding = self.sim.tissue.embed_inside(self.renderer.scatterers_rest_mm)
        self._w_movable = embedding.W
        self._rest_movable = embedding.rest_mm
        self._all_movable = np.ones(len(self._movable), bool)
        self._embedded = True

    # ----------------------------------------------------------------------------- truth

    @property
    def true_tip_mm(self) -> np.ndarray:
        """The simulator's tip: on the needle's (bevel-bent) path, not on the planned axis."""
        return self.sim.tip_mm

    @property
    def depth_mm(self) -> float:
        return 0.0 if self.state is None else float(self.state.depth_mm)

    @property
    def speed_mm_s(self) -> float:
        return 0.0 if self.state is None else float(self.state.speed_mm_s)

    @property
    def applied_force_n(self) -> float:
        """The force the needle applies to the tissue in the last step (N)."""
        return 0.0 if self.state is None else float(self.state.forces.applied_n)

    @property
    def true_target_mm(self) -> np.ndarray:
        """The moving target (read-only; interpolated once per physics step, read many times)."""
        if self._target_mm is None:
            # the physics step's own reading (the same interpolation): not a second sparse product
            self._target_mm = np.array(self.sim.state.target_mm, dtype=float)
            self._target_mm.flags.writeable = False
        return self._target_mm

    # ----------------------------------------------------------------------------- stepping

    def apply_action(self, action: float) -> None:
        """Scale the action in [-1, 1] to the control mode's command and step the physics."""
        t0 = time.perf_counter()
        mode = self.cfg.env.control_mode
        self.state = self.sim.step(action * self.sim.command_limit(mode), mode)
        self._target_mm = None  # the tissue moved
        self.stage_ms = {"physics": (time.perf_counter() - t0) * 1e3}
        self.time_s = float(self.state.time_s)

    def observe_frame(self) -> None:
        """Render, localize and track the current frame; queue what the image tells.

        A lost frame (``env.frame_drop_prob``) is neither rendered nor localized: the trackers
        predict and the agent sees the last image again. A miss (``env.localizer_miss_prob``)
        discards the localizer's detection on a frame that arrived. A false detection
        (``env.false_detection_prob``) replaces the tip's result on a frame that arrived by an
        outlier (see :meth:`_false_detection`).
        """
        env = self.cfg.env
        # both draws every frame, whatever the probabilities: one fault does not shift the other
        # (scalar draws: the numbers of uniform(size=2), without its per-call cost)
        u_lost, u_missed = self.fault_rng.random(), self.fault_rng.random()
        p_lost, p_missed = self._fault_probs
        lost = u_lost < p_lost and bool(self._seen)  # the reset's frame always arrives
        missed = u_missed < p_missed
        t0 = time.perf_counter()
        if self.surrogate is not None:  # the renderer's geometry only: what the frame would show
            self._move_probe()
            self.truth = self.renderer.truth(self.sim.shaft())
        elif not self.images:
            self._move_probe()
            self.truth = None
        elif lost:
            self.truth = self.renderer.truth(self.sim.shaft())
        else:
            self._render()
            self._move_probe()
        self._note_truth()
        t1 = time.perf_counter()
        self.localization = self._false_detection(self._localize(lost, bool(missed)), lost)
        t2 = time.perf_counter()
        measured = self._tip_measurement()
        self.estimate = self.tracker.step(measured, self._velocity_input())
        self.tip_gated = bool(self.estimate.gated)
        t3 = time.perf_counter()
        self._sense_target(lost)
        t4 = time.perf_counter()
        self.stage_ms.update({"render": (t1 - t0) * 1e3, "localize": (t2 - t1) * 1e3,
                              "track": (t3 - t2) * 1e3, "target": (t4 - t3) * 1e3})  # fmt: skip
        self.tip_measured = measured is not None
        self.frames_since = 0 if self.tip_measured else min(MAX_FRAMES_SINCE, self.frames_since + 1)
        # the image observation is made once per frame, and only where the agent sees it
        image = image_observation(self.frame, self._image_shape) if self._shows_image else None
        if lost and self._seen:
            image = self._seen[-1][1]  # nothing new arrived: the last image stays on screen
        self._seen.append((self._image_reading(), image))
        while len(self._seen) > env.latency_frames + 1:
            self._seen.popleft()

    def _scatterers(self) -> tuple[np.ndarray, np.ndarray]:
        """The speckle where the tissue is now, and which of it may move (the renderer's mask).

        Only the mesh deforms; when the tissue moves (``tissue_motion``) the anatomy around the
        mesh moves with its supports, so that the speckle has no seam at the mesh's edge (the
        localizer would take a straight seam for a needle).
        """
        tissue = self.sim.tissue
        inside = self._rest_movable + self._w_movable @ tissue.u_mm
        if not self.cfg.tissue_motion.moves:
            return inside, self._movable
        everywhere = self.renderer.scatterers_rest_mm + tissue.boundary_mm
        everywhere[self._movable] = inside
        return everywhere, self._all_movable

    def _note_truth(self) -> None:
        """What this frame shows of the needle: misaligned, and its deepest visible point."""
        if self.truth is None:  # sensing=oracle: the oracle sees the tip
            self.misaligned = bool(self.sim.state.misaligned)
            self.visible = {"tip_mm": np.array(self.true_tip_mm, dtype=float),
                            "length_mm": self.depth_mm, "reaches_tip": True}  # fmt: skip
            return
        t = self.truth
        self.misaligned = bool(t.misaligned)
        seg = t.visible_segment_mm
        self.visible = {
            "tip_mm": None if t.visible_tip_mm is None else np.array(t.visible_tip_mm, float),
            "length_mm": 0.0 if seg is None else vector_norm(seg[1] - seg[0]),
            "reaches_tip": bool(t.tip_visible),
        }

    def _surrogate_state(self) -> SurrogateState:
        tangent = self.sim.path.tangent(max(self.depth_mm, 0.0))
        vis = self.visible
        tip = None if vis["tip_mm"] is None else self.to_image(vis["tip_mm"])
        return SurrogateState(tip, self.to_image(self.true_tip_mm), tangent, vis["length_mm"],
                              vis["reaches_tip"], angle_of(tangent),
                              self.to_image(self.true_target_mm))  # fmt: skip

    def _render(self) -> None:
        positions, movable = self._scatterers()
        self.frame, self.truth = self.renderer.render(positions, self.sim.shaft(), movable=movable)

    def _localize(self, lost: bool, missed: bool) -> LocalizationResult:
        """The localizer's result on this frame, or a not-detected one with the fault's reason."""
        if lost:
            return not_detected("frame lost")
        if self.surrogate is not None:
            result = self.surrogate.tip(self._surrogate_state())
            return not_detected("detection discarded (localizer_miss_prob)") if missed else result
        if not self.images:  # sensing=oracle
            path, depth = self.sim.path, max(self.depth_mm, 0.0)
            angle = angle_of(path.tangent(depth))
            result = oracle_detection(self.to_image(self.true_tip_mm), angle,
                                      self.cfg.env.oracle_noise_mm, self.noise_rng,
                                      self.cfg.geometry.pixel_mm)  # fmt: skip
            return not_detected("detection discarded (localizer_miss_prob)") if missed else result
        # the previous detection narrows the fast mode's search (it falls back to the full frame)
        last = self.localization
        prior = last if last is not None and last.detected else None
        if self.plugin is None:
            entry_px = self.planned_entry_mm / self.cfg.geometry.pixel_mm
            result = self.localizer.localize(self.frame, prior=prior, entry_px=entry_px)
        else:
            frame = self.frame.view()
            frame.flags.writeable = False  # a plug-in must not draw on the agent's image
            result = self.plugin.localize(frame, self.cfg.geometry.pixel_mm,
                                          self.localizer_prior(prior))  # fmt: skip
        if missed and result.detected:
            return not_detected("detection discarded (localizer_miss_prob)")
        return result

    def _false_detection(self, result: LocalizationResult, lost: bool) -> LocalizationResult:
        """With ``env.false_detection_prob``, an outlier instead of ``result``: a detection at
        a point ``env.false_detection_distance_range_mm`` from the true tip in a random
        direction (a reverberation, a bright speckle chain or another structure taken for the
        tip), along the planned axis. Its own random stream, drawn every frame (lost ones too):
        the other streams, and the episodes with the probability at 0, stay as they were."""
        rng = self.outlier_rng  # uniform(size=3)'s numbers, drawn as scalars
        u, distance_u, turn = rng.random(), rng.random(), rng.random()
        env = self.cfg.env
        if lost or u >= env.false_detection_prob:
            return result
        lo, hi = env.false_detection_distance_range_mm
        phi = 2.0 * np.pi * turn
        point = self.to_image(self.true_tip_mm) + (lo + distance_u * (hi - lo)) * np.array(
            [np.cos(phi), np.sin(phi)])  # fmt: skip
        return false_detection(point, self.planned_angle_deg, self.cfg.geometry.pixel_mm)

    def localizer_prior(self, previous: LocalizationResult | None = None) -> LocalizerPrior:
        """What a plug-in localizer is told before this frame: the planned angle and entry
        (through the calibration), the Kalman filter's predicted tip, the last detection and
        the encoder's depth."""
        x = np.asarray(self.tracker.kf.x, dtype=float).reshape(-1)
        velocity = self._velocity_input()
        velocity = x[2:4] if velocity is None else velocity
        return LocalizerPrior(
            planned_angle_deg=float(self.planned_angle_deg),
            planned_entry_mm=self.planned_entry_mm.copy(),
            predicted_tip_mm=x[:2] + self.cfg.dt_s * np.asarray(velocity, dtype=float),
            previous=previous,
            depth_mm=self.depth_mm,
        )

    def _move_probe(self) -> None:
        """Where the probe is now, and the frame as it sees it (see imaging.probe)."""
        motion = self.cfg.probe_motion
        if not motion.moves:
            return
        p = self.params
        self.probe_offset_mm = probe_offset_mm(
            self.time_s, p.probe_drift_mm_s, motion.breathing_amplitude_mm,
            motion.breathing_frequency_hz, p.probe_phase_rad,
        )  # fmt: skip
        if self.images:  # without the image loop there is no frame to shift
            px = self.cfg.geometry.pixel_mm
            self.frame = shift_frame(self.frame, -self.probe_offset_mm / px)

    def to_image(self, world_mm: np.ndarray) -> np.ndarray:
        """World (reset's image frame) millimetres in the current image frame."""
        return np.asarray(world_mm, dtype=float) - self.probe_offset_mm

    def _tip_measurement(self) -> np.ndarray | None:
        """What the Kalman filter is fed: the localizer's tip (``tip_sensing=image``), or the
        true tip (``oracle``: the reference that says what the image loop costs)."""
        injected = self.localization.reason == FALSE_DETECTION  # the fault reaches the oracle too
        if self.cfg.env.tip_sensing == "oracle" and self.images and not injected:
            return self.to_image(self.true_tip_mm)
        return self.localization.tip_mm if self.localization.detected else None

    def _velocity_input(self) -> np.ndarray | None:
        """The robot's own tip velocity: encoder speed along its planned axis, as it believes it
        to lie in the image (through the calibration)."""
        if not self.cfg.tracker.robot_velocity_input:
            return None
        return self.speed_mm_s * self.planned_axis

    def _noisy(self, point_mm: np.ndarray) -> np.ndarray:
        return point_mm + self.noise_rng.normal(0.0, self.cfg.env.target_noise_mm, 2)

    def _sense_target(self, lost: bool = False) -> None:
        """The target in this frame: detected near its track and tracked, or the noisy truth;
        on a lost frame the tracker predicts (the truth sensing holds its last value)."""
        if lost:
            if self.cfg.env.target_sensing != "truth" and (self.images or self.surrogate):
                self.seen_target_mm = self.target_tracker.step(None).position_mm
            self.target_detected = False
            self.target_measured_mm = None
            self.target_covered = False
            return
        self.target_covered = self._needle_covers_target()
        if self.surrogate is not None:
            centre = self.surrogate.target(self.to_image(self.true_target_mm),
                                           covered=self.target_covered)
            estimate = self.target_tracker.step(centre)
            self.target_measured_mm = centre
            self.seen_target_mm, self.target_detected = estimate.position_mm, centre is not None
            return
        if self.cfg.env.target_sensing == "truth" or not self.images:
            self.seen_target_mm = self._noisy(self.to_image(self.true_target_mm))
            self.target_detected = True
            self.target_measured_mm = self.seen_target_mm
            return
        d = self.target_detector.detect(self.frame, prior_mm=self.target_tracker.position_mm,
                                        expected_radius_mm=self.params.lesion_radius_mm,
                                        needle_mm=self._known_needle_mm())  # fmt: skip
        estimate = self.target_tracker.step(d.centre_mm if d.detected else None)
        self.target_detection = d
        self.target_measured_mm = d.centre_mm if d.detected else None
        self.seen_target_mm, self.target_detected = estimate.position_mm, bool(d.detected)

    def _known_needle_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """The needle as the robot knows it from the image: its entry and the Kalman tip."""
        return self.planned_entry_mm, np.asarray(self.estimate.position_mm, dtype=float)

    def _needle_covers_target(self) -> bool:
        """The image detector's rule (the surrogate follows it): the needle as known lies on the
        tracked target (its echo hides it), so this frame's answer is "not detected"."""
        if self.surrogate is None and (self.cfg.env.target_sensing == "truth" or not self.images):
            return False
        prior = self.target_tracker.position_mm
        return prior is not None and self.target_detector.covers(
            prior, self.params.lesion_radius_mm, self._known_needle_mm())

    def _image_reading(self) -> dict[str, float]:
        """What the image tells now: the observation's ``image`` entries by name."""
        loc, est = self.localization, self.estimate
        (tip_x, tip_y), (tip_vx, tip_vy) = est.position_mm, est.velocity_mm_s
        return {
            "tip_x_mm": tip_x, "tip_y_mm": tip_y, "tip_vx_mm_s": tip_vx, "tip_vy_mm_s": tip_vy,
            "target_x_mm": self.seen_target_mm[0], "target_y_mm": self.seen_target_mm[1],
            "target_detected": float(self.target_detected),
            "detected": float(self.tip_measured),
            "frames_since_detection": float(self.frames_since),
            "angle_deg": float(loc.angle_deg if loc.detected else self.planned_angle_deg),
        }  # fmt: skip

    def robot_reading(self) -> dict[str, float]:
        """What the robot knows now: the encoder, and its plan as it believes it in the image."""
        return {
            "depth_mm": self.depth_mm,
            "speed_mm_s": self.speed_mm_s,
            "planned_entry_x_mm": float(self.planned_entry_mm[0]),
            "planned_entry_y_mm": float(self.planned_entry_mm[1]),
            "planned_angle_deg": float(self.planned_angle_deg),
        }

    def delayed_reading(self) -> tuple[dict[str, float], np.ndarray | None]:
        """The image reading and the image observation (H, W, 1) that the agent sees now.

        ``latency_frames`` old: the oldest queued frame, the first one repeated at the start.
        The image is None when the observation mode shows none (``obs_mode="state"``).
        """
        return self._seen[0]

    # ----------------------------------------------------------------------------- reporting

    def info(self) -> dict[str, Any]:
        """Ground truth and diagnostics (not seen by the agent)."""
        loc, est, s = self.localization, self.estimate, self.state
        kalman_mm, tip = np.asarray(est.position_mm, dtype=float), self.true_tip_mm
        forces = {} if s is None else dict(vars(s.forces))  # NeedleForces' fields, in order
        return {
            "time_s": self.time_s,
            "true_tip_mm": self.true_tip_mm,
            "true_target_mm": self.true_target_mm,
            "target_shift_mm": float(self.sim.tissue.target_shift_mm),
            "target_distance_mm": vector_norm(self.true_tip_mm - self.true_target_mm),
            "localizer": {
                "detected": bool(loc.detected),
                "tip_mm": None if loc.tip_mm is None else np.asarray(loc.tip_mm),
                "angle_deg": loc.angle_deg,
                "confidence": float(loc.confidence),
                "reason": loc.reason,
            },
            "visible": dict(self.visible),
            "target_detector": {
                "detected": self.target_measured_mm is not None,
                "centre_mm": self.target_measured_mm,
                "covered": self.target_covered,  # the needle lay on the tracked target
            },
            "kalman_tip_mm": kalman_mm,
            "tip_estimate_error_mm": vector_norm(kalman_mm - self.to_image(tip)),
            "probe_offset_mm": self.probe_offset_mm.copy(),
            "detected": bool(loc.detected),
            "tip_gated": self.tip_gated,
            "misaligned": self.misaligned,
            "forces_n": forces,
            "depth_mm": self.depth_mm,
            "speed_mm_s": self.speed_mm_s,
            **({"stage_ms": dict(self.stage_ms)} if self.cfg.env.info_stage_ms else {}),
        }

    def display_frame(self) -> np.ndarray:
        """The current frame; without the image loop (``sensing=oracle``) rendered now, for
        display only (the sensing never sees it)."""
        if self.images:
            return self.frame
        if not self._embedded:  # the oracle has none, the surrogate's makes no frame
            self._build_renderer()
        self._render()
        if self.cfg.probe_motion.moves:
            px = self.cfg.geometry.pixel_mm
            self.frame = shift_frame(self.frame, -self.probe_offset_mm / px)
        return self.frame

    def overlay_data(self) -> dict[str, Any]:
        """What :func:`needle_gym.envs.overlay.draw_overlay` needs for the paper's Fig. 3 view."""
        return {
            "frame": self.display_frame(),
            "pixel_mm": self.cfg.geometry.pixel_mm,
            "roi_corners_mm": self.to_image(self.roi.corners_mm()),
            "true_tip_mm": self.to_image(self.true_tip_mm),
            "estimate": self.localization,
            "kalman_mm": np.asarray(self.estimate.position_mm),
            "target_mm": self.to_image(self.true_target_mm),
            "lesion_radius_mm": self.params.lesion_radius_mm,
            "misaligned": self.misaligned,
            "mesh_nodes_mm": self.to_image(self.sim.tissue.node_positions_mm),
            "mesh_triangles": self.sim.tissue.triangles,
            "entry_mm": self.to_image(self.entry_mm),
        }
