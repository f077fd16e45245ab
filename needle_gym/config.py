"""Configuration: one frozen dataclass per stage, YAML loading, merging and validation.

Defaults live in ``configs/default.yaml`` (mirrored by the dataclass defaults, a test keeps the
two equal); a medium preset (``configs/media/<name>.yaml``) and keyword overrides merge on top::

    cfg = load_config(medium="agar", tissue={"youngs_modulus_kpa": 40})

Every field carries its allowed range in its metadata. A pair field named ``*_range`` (or
``*_range_<unit>``) is a ``[low, high]`` interval: two finite numbers, each in the field's range,
with ``low <= high`` (``dynamic_range_db``, a single level in dB, is not a pair). An unknown key,
a wrong type or a value out of range raises one ``ValueError`` naming the key, the value and what
is allowed.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from needle_gym.config_fields import bounded, build_section, merge, replace_fields, to_dict

__all__ = ["bounded", "build_section", "merge", "to_dict"]  # re-exported: the config's API

# The choice lists, defined here once; every other module, agent and script refers to these.
MEDIA = ("water", "water_ethanol", "gelatin", "agar", "gelatin_agar")  # the paper's five media
MATERIALS = ("elastic", "fluid")  # tissue model: FEM block, or a liquid (drag only)
PLANES = ("strain", "stress")  # 2D elasticity assumption
BOUNDARIES = ("fixed_far_and_sides", "fixed_far", "fixed_sides")  # fixed edges of the tissue ROI
LOCALIZER_MODES = ("fast", "faithful")
# the built-in localizers by name (see needle_gym.localization.plugins); "module:Class" too
LOCALIZER_NAMES = ("gabor", "fast", "faithful", "hough", "cnn", "cnn_onnx", "oracle",
                   "surrogate")  # fmt: skip
TIP_PROFILES = ("step", "amplitude", "response")  # the tip: amplitude step fit, level crossings
CONTROL_MODES = ("velocity", "force")  # what the action commands along the insertion axis
OBS_MODES = ("state", "image", "both")
TIP_SENSING = ("image", "oracle")  # what the Kalman tip tracker is fed
TARGET_SENSING = ("image", "truth")  # where the target in the observation comes from
SENSING = ("image", "surrogate", "oracle")  # how the trackers are fed (see envs.sensing)
TASKS = ("reach", "insert_retract")
# what turns the localizer's tips into the observed tip: the Kalman filter with its outlier gate
# (the default), the Kalman filter without it, or the raw detections held between frames
TRACKER_MODES = ("gated", "kalman", "raw")


# ----------------------------------------------------------------------------- stage configs


@dataclass(frozen=True)
class GeometryConfig:
    """Image frame and insertion geometry, in image millimetres (x right, y down)."""

    image_width_px: int = bounded(640, 16, 4096)
    image_height_px: int = bounded(480, 16, 4096)
    pixel_mm: float = bounded(0.08, 0.005, 1.0)
    insertion_angle_deg: float = bounded(30.0, 0.0, 180.0, lo_open=True, hi_open=True)
    entry_mm: tuple[float, float] = bounded((4.0, 4.0), -1000.0, 1000.0)
    target_mm: tuple[float, float] = bounded((25.65, 16.5), -1000.0, 1000.0)
    needle_roi_width_mm: float = bounded(6.0, 0.5, 100.0)
    roi_margin_mm: float = bounded(10.0, 0.0, 200.0, doc="tissue ROI extends past the target")


@dataclass(frozen=True)
class TissueConfig:
    """Linear-elastic tissue block meshed inside the rotated insertion ROI."""

    material: str = bounded("elastic", choices=MATERIALS)
    youngs_modulus_kpa: float = bounded(30.0, 1.0, 500.0)
    poisson_ratio: float = bounded(0.45, 0.0, 0.5, hi_open=True)
    density_kg_m3: float = bounded(1050.0, 500.0, 3000.0)
    thickness_mm: float = bounded(
        10.0, 0.1, 1000.0, doc="out-of-plane depth: scales stiffness, mass and forces"
    )
    rayleigh_alpha_per_s: float = bounded(2.0, 0.0, 1000.0)
    rayleigh_beta_s: float = bounded(0.005, 0.0, 10.0)
    nodes_along: int = bounded(11, 2, 400)
    nodes_across: int = bounded(24, 2, 400)
    plane: str = bounded("strain", choices=PLANES)
    boundary: str = bounded("fixed_far_and_sides", choices=BOUNDARIES)
    damage_force_n: float = bounded(
        8.0, 0.01, 1000.0, doc="needle force above which the tissue is damaged (the task fails)"
    )
    integrator_rho_inf: float = bounded(
        0.5, 0.0, 1.0, doc="generalized-alpha spectral radius at dt*omega -> inf (1 = Newmark)"
    )


@dataclass(frozen=True)
class NeedleConfig:
    """Needle, robot insertion axis, and the needle-tissue force model (Okamura et al. 2004)."""

    diameter_mm: float = bounded(0.718, 0.1, 5.0, doc="22 G outer diameter")
    length_mm: float = bounded(100.0, 5.0, 500.0)
    carriage_mass_kg: float = bounded(0.5, 0.001, 100.0)
    axis_friction_n: float = bounded(0.1, 0.0, 100.0, doc="Coulomb friction of the robot axis")
    axis_damping_n_s_per_mm: float = bounded(
        0.1, 0.0, 100.0, doc="viscous losses of the axis drive (motor and screw), per mm/s"
    )
    max_speed_mm_s: float = bounded(10.0, 0.01, 1000.0)
    max_accel_mm_s2: float = bounded(100.0, 0.01, 1e5)
    max_force_n: float = bounded(5.0, 0.01, 1000.0, doc="the actuator's force limit")
    surface_stiffness_n_mm: float = bounded(0.3, 0.0, 100.0, doc="pre-puncture spring")
    puncture_force_n: float = bounded(1.0, 0.0, 100.0)
    friction_n_per_mm: float = bounded(0.01, 0.0, 10.0, doc="shaft friction per inserted mm")
    cutting_force_n: float = bounded(0.5, 0.0, 100.0)
    fluid_drag_n_s_per_mm2: float = bounded(
        1e-4, 0.0, 1.0, doc="viscous drag per inserted mm per mm/s (fluid media)"
    )
    retract_limit_mm: float = bounded(
        10.0, 0.0, 500.0, doc="how far the tip may retract behind the entry surface"
    )
    substep_s: float = bounded(
        0.01, 1e-5, 1.0, doc="longest needle sub-step (accuracy; stable at any value)"
    )
    bevel_curvature_per_m: float = bounded(
        0.0, 0.0, 100.0,
        doc="curvature 1/R of the bevel tip's path (Webster et al. 2006); 0 = straight",
    )
    # internal membranes (fascia, a capsule) below the surface, each a spring that holds the tip
    # until its puncture force, then gives way (Okamura et al. 2004; Jiang et al. 2014); drawn
    # per episode, so their depths are unknown to a controller
    layers_n: int = bounded(0, 0, 10, doc="internal membranes the tip must puncture")
    layer_depth_range_mm: tuple[float, float] = bounded(
        (5.0, 20.0), 0.0, 500.0, doc="depth along the axis, each drawn uniformly"
    )
    layer_puncture_range_n: tuple[float, float] = bounded(
        (0.5, 1.5), 0.0, 100.0, doc="each membrane's puncture force, drawn uniformly"
    )
    layer_stiffness_n_mm: float = bounded(0.5, 0.0, 100.0, doc="a membrane's spring while tented")


@dataclass(frozen=True)
class OutOfPlaneConfig:
    """Random misalignment between needle and image plane: events with onset, duration, size."""

    event_rate_per_s: float = bounded(0.05, 0.0, 100.0)
    duration_range_s: tuple[float, float] = bounded((0.5, 2.0), 0.0, 1000.0)
    offset_range_mm: tuple[float, float] = bounded((1.0, 4.0), 0.0, 100.0)
    tilt_range_deg: tuple[float, float] = bounded((0.5, 3.0), 0.0, 45.0)
    ramp_s: float = bounded(0.2, 0.0, 100.0, doc="onset/offset ramp of an event")


@dataclass(frozen=True)
class UltrasoundConfig:
    """Probe and B-mode renderer (read by :mod:`needle_gym.imaging`; medium appearance too)."""

    # probe (GE 11L-like linear array; the paper's LOGIQ P5)
    center_frequency_mhz: float = bounded(10.0, 1.0, 30.0)
    bandwidth_frac: float = bounded(0.4, 0.1, 1.5, doc="-6 dB pulse-echo fractional bandwidth")
    speed_of_sound_m_s: float = bounded(1540.0, 1000.0, 2000.0)
    aperture_mm: float = bounded(8.0, 1.0, 100.0, doc="active aperture width")
    focus_depth_mm: float = bounded(20.0, 1.0, 300.0, doc="transmit focus")
    depth_of_field_mm: float = bounded(
        15.0, 0.5, 1000.0, doc="depth from the focus at which the beam is sqrt(2) wider"
    )
    slice_thickness_mm: float = bounded(1.5, 0.1, 20.0, doc="elevation beam FWHM")
    # display chain
    dynamic_range_db: float = bounded(70.0, 10.0, 120.0)
    gain_db: float = bounded(28.0, -60.0, 120.0, doc="grey level (dB above black) of 0 dB tissue")
    tgc_compensation_frac: float = bounded(
        0.8, 0.0, 1.5, doc="fraction of the round-trip attenuation undone by TGC"
    )
    noise_floor_db: float = bounded(-30.0, -120.0, 0.0, doc="electronic noise vs 0 dB tissue")
    # medium appearance
    scatterer_density_per_mm2: float = bounded(50.0, 0.0, 400.0)
    echogenicity_db: float = bounded(0.0, -60.0, 30.0, doc="background speckle level")
    attenuation_db_cm_mhz: float = bounded(0.5, 0.0, 10.0)
    scatterer_margin_mm: float = bounded(1.0, 0.0, 50.0, doc="scatterers beyond the image edge")
    lesion_radius_mm: float = bounded(3.0, 0.0, 50.0, doc="suspicious region around the target")
    lesion_echogenicity_db: float = bounded(-6.0, -60.0, 30.0, doc="relative to the background")
    bead_density_per_mm2: float = bounded(
        0.0, 0.0, 400.0, doc="a bright bead of lesion_radius_mm at the target (0: none)"
    )
    bead_echogenicity_db: float = bounded(6.0, -60.0, 40.0, doc="the bead vs 0 dB tissue")
    # needle echo
    needle_echo_db: float = bounded(30.0, -20.0, 80.0, doc="shaft echo at normal incidence")
    needle_specular_width_deg: float = bounded(
        20.0, 1.0, 90.0, doc="beam-shaft angle at which the specular echo falls to exp(-1/2)"
    )
    needle_diffuse_frac: float = bounded(0.15, 0.0, 1.0, doc="angle-independent echo part")
    tip_echo_db: float = bounded(6.0, 0.0, 40.0, doc="bevel tip brighter than the shaft")
    reverb_count_n: int = bounded(4, 0, 20)
    reverb_decay_db: float = bounded(6.0, 0.0, 60.0, doc="loss per reverberation echo")
    shadow_db: float = bounded(4.0, 0.0, 60.0, doc="echo loss beneath the shaft")
    visibility_db: float = bounded(6.0, 0.0, 40.0, doc="needle visible this far above background")


@dataclass(frozen=True)
class LocalizerConfig:
    """The needle localizer: which one (``name``), and the paper's two-stage Gabor localizer's
    settings (read by :mod:`needle_gym.localization`).

    ``name``: ``gabor`` (the default: the Gabor localizer in ``mode``), ``fast``, ``faithful``,
    ``hough``, ``cnn`` (the learned localizer), ``oracle``, ``surrogate`` (these two select
    ``env.sensing``), or a plug-in as
    ``"module:Class"`` (see :mod:`needle_gym.localization.plugins`).
    """

    name: str = "gabor"  # checked in __post_init__: a built-in name or "module:Class"
    mode: str = bounded("fast", choices=LOCALIZER_MODES)
    gabor_wavelength_mm: float = bounded(1.0, 0.05, 20.0, doc="period across the needle")
    gabor_sigma_mm: float = bounded(0.5, 0.02, 20.0, doc="Gaussian envelope across the needle")
    gabor_gamma: float = bounded(0.5, 0.05, 1.0, doc="aspect ratio: envelope along = sigma/gamma")
    gabor_ksize_mm: float = bounded(2.5, 0.1, 50.0, doc="kernel side (made odd, >= 3 px)")
    median_ksize_px: int = bounded(7, 3, 15, doc="the paper's 7x7 median (odd)")
    alpha_range: tuple[float, float] = bounded((1.0, 4.0), 0.1, 20.0, doc="clip of alpha")
    angle_window_deg: float = bounded(10.0, 0.5, 90.0, doc="RANSAC angles: reference +/- this")
    bank_orientations_n: int = bounded(12, 4, 72, doc="Gabor bank when no reference angle")
    ransac_iterations_n: int = bounded(256, 8, 10000)
    ransac_inlier_px: float = bounded(2.0, 0.1, 50.0, doc="distance to the line, full-res px")
    ransac_max_points_n: int = bounded(3000, 50, 1000000, doc="subsampled above this")
    ransac_seed: int = bounded(12345, 0, 2**31 - 1, doc="fixed per frame: deterministic")
    max_gap_mm: float = bounded(1.0, 0.0, 50.0, doc="gaps bridged along the needle")
    min_length_mm: float = bounded(5.0, 0.1, 200.0, doc="shorter needle runs are rejected")
    entry_min_length_mm: float = bounded(
        0.0, 0.0, 200.0, doc="a run that starts at the planned entry may be this short (0: off)"
    )
    entry_tolerance_mm: float = bounded(
        7.5, 0.0, 50.0,
        doc="how near the planned entry such a run must start (the robot's calibration error)",
    )
    entry_min_line_contrast: float = bounded(
        5.5, 1.0, 1000.0, doc="and the line contrast such a run needs (fewer samples: higher)"
    )
    roi_width_mm: float = bounded(3.0, 0.2, 100.0)
    roi_margin_mm: float = bounded(6.0, 0.0, 100.0, doc="ROI extends past the stage-1 run")
    tip_window_mm: float = bounded(1.5, 0.1, 50.0, doc="evidence window of the tip model")
    tip_sigma_mm: float = bounded(0.3, 0.02, 20.0, doc="spread across the axis, tip model")
    tip_profile: str = bounded("step", choices=TIP_PROFILES)
    tip_level: float = bounded(
        0.35, 0.05, 0.95, doc="tip where the axis profile falls to this fraction of the shaft's"
    )
    tip_smooth_mm: float = bounded(0.15, 0.0, 5.0, doc="amplitude profile: box half-width")
    min_confidence: float = bounded(0.3, 0.0, 1.0, doc="below this: not detected")
    min_line_contrast: float = bounded(
        4.0, 1.0, 1000.0, doc="line response over the median response: below, not a needle"
    )
    shaft_gap_mm: float = bounded(6.0, 0.0, 200.0, doc="gaps bridged when following the shaft")
    shaft_segment_mm: float = bounded(1.5, 0.1, 100.0, doc="shortest shaft segment past a gap")
    entry_gap_mm: float = bounded(
        5.0, 0.0, 100.0, doc="no angle given: a shaft end this near the scan area's edge entered"
    )
    max_steepness_deg: float = bounded(
        80.0, 10.0, 90.0, doc="no angle given: steeper lines are no in-plane needle (rulers, bars)"
    )
    border_mm: float = bounded(0.5, 0.0, 100.0, doc="frame-edge band not used by the line fit")
    near_field_mm: float = bounded(
        3.5, 0.0, 1000.0, doc="depth not used by the line fit (transducer face, reverberation)"
    )
    fast_scale: int = bounded(2, 1, 8, doc="fast mode: stage 1 downscale factor")
    fast_max_pixel_mm: float = bounded(
        0.16, 0.001, 10.0, doc="fast mode: stage 1 downscaled only while its pixels stay this fine"
    )
    fast_gabor_ksize_mm: float = bounded(
        2.0, 0.1, 50.0, doc="fast mode: stage-1 kernel side (13 px at 1/2 scale)"
    )
    fast_median_ksize_px: int = bounded(
        5, 3, 15, doc="fast mode: median size (odd; 5x5 has OpenCV's fast path, 7x7 does not)"
    )
    fast_ransac_iterations_n: int = bounded(
        64, 8, 10000, doc="fast mode: RANSAC hypotheses (pairs >= min_length_mm / 2 apart)"
    )
    fast_ransac_max_points_n: int = bounded(
        800, 50, 1000000, doc="fast mode: evenly subsampled above this"
    )
    fast_ransac_preselect_n: int = bounded(
        8, 0, 10000, doc="fast mode: hypotheses scored on all points (0: all of them)"
    )
    prior_window_mm: float = bounded(
        3.0, 0.1, 100.0, doc="fast mode with a prior: stage 1 only this far from its axis"
    )
    wall_offset_mm: float = bounded(
        0.359, 0.0, 10.0, doc="echo at the front wall: tip moved this far away from the probe "
        "(needle diameter / 2; 0.359 for 22 G)"
    )

    def __post_init__(self) -> None:
        module, sep, attr = self.name.partition(":")
        if self.name not in LOCALIZER_NAMES and not (sep and module and attr):
            raise ValueError(f"localizer.name={self.name!r}: expected one of "
                             f"{', '.join(LOCALIZER_NAMES)}, or 'module:Class'")  # fmt: skip


@dataclass(frozen=True)
class TrackerConfig:
    """Kalman tip tracker (read by :mod:`needle_gym.localization.tracking`)."""

    mode: str = bounded(
        "gated", choices=TRACKER_MODES,
        doc="gated: Kalman + chi2 gate; kalman: no gate; raw: the detections, held between them",
    )
    gate_chi2: float = bounded(13.8, 0.1, 1e6, doc="Mahalanobis^2 gate (2 dof, p=0.999)")
    process_accel_mm_s2: float = bounded(
        20.0, 1e-6, 1e6, doc="white-noise acceleration std of Q (Q_discrete_white_noise)"
    )
    measurement_std_mm: float = bounded(0.5, 1e-6, 1e3, doc="R = std^2 * I")
    initial_velocity_std_mm_s: float = bounded(10.0, 1e-6, 1e6, doc="P0 velocity std")
    max_rejections_n: int = bounded(
        5, 1, 100000, doc="consecutive gated measurements after which the track restarts there"
    )
    robot_velocity_input: bool = True  # the env feeds the encoder speed as a known input
    input_position_std_mm: float = bounded(
        0.05, 1e-6, 100.0, doc="Q with a velocity input: per-frame position noise"
    )
    input_velocity_std_mm_s: float = bounded(
        1.0, 1e-6, 1e4, doc="Q with a velocity input: velocity noise"
    )


POLARITIES = ("dark", "bright")  # a hypoechoic lesion, or a bright bead (fluid media)


@dataclass(frozen=True)
class TargetDetectorConfig:
    """Target (lesion or bead) detector and its tracker (:mod:`needle_gym.localization.target`)."""

    work_pixel_mm: float = bounded(
        0.32, 0.005, 10.0, doc="the frame is area-averaged down to about this pixel size"
    )
    default_radius_mm: float = bounded(3.0, 0.1, 50.0, doc="expected radius when none is given")
    surround_frac: float = bounded(
        1.7, 1.1, 5.0, lo_open=True, doc="outer radius of the surround ring / the radius"
    )
    min_contrast_grey: float = bounded(
        8.0, 0.0, 255.0, doc="ring vs disk mean grey difference below which: not detected"
    )
    min_snr: float = bounded(6.0, 0.0, 1e6, doc="contrast over its speckle noise: below, missed")
    radius_range_frac: tuple[float, float] = bounded(
        (0.5, 1.6), 0.05, 10.0, doc="measured radius / expected: outside, not detected"
    )
    search_radius_mm: float = bounded(6.0, 0.1, 1000.0, doc="centres searched this near a prior")
    needle_exclusion_mm: float = bounded(
        1.5, 0.0, 100.0, doc="centres kept this far beyond the target radius from the needle"
    )
    track_process_std_mm_s: float = bounded(
        2.0, 1e-6, 1e4, doc="tracker: random-walk speed of the target (tissue motion)"
    )
    track_measurement_std_mm: float = bounded(0.3, 1e-6, 1e3, doc="tracker: R = std^2 I")
    track_gate_chi2: float = bounded(13.8, 0.1, 1e6, doc="tracker: Mahalanobis^2 gate (2 dof)")
    # A target does not jump: a run of gated detections elsewhere is the needle's echo (its
    # reverberation and comet tail look like a bead in a fluid), and restarting there loses the
    # target for good. 400 frames (20 s, the episode) in a row: in practice never.
    track_max_rejections_n: int = bounded(
        400, 1, 100000, doc="tracker: consecutive gated detections after which it restarts there"
    )


@dataclass(frozen=True)
class CalibrationConfig:
    """The robot-to-image calibration's error, drawn at reset (robot frame vs image frame).

    The robot knows its entry point and planned axis in its own frame and maps them into the
    image through a calibration (probe calibration and hand-eye calibration). Its error is a
    rigid transform: a rotation about the image origin and a translation, each component
    Gaussian with these standard deviations. Sources: N-wire calibration of a handheld linear
    probe, distance from ground truth 2.44 +- 1.44 mm axial, 1.21 +- 0.88 mm lateral (Welch et
    al., SPIE Medical Imaging 2013); freehand cross-wire reproducibility 1.50 +- 1.08 mm (J.
    Healthcare Eng. 2018). A Gaussian error of std s has a mean magnitude of 0.8 s: the defaults
    (1.5 mm lateral, 2.5 mm axial, 1 deg) give mean errors of 1.2 mm lateral (Welch's 1.21) and
    2.0 mm axial (between the freehand 1.5 and Welch's 2.44). Zero everywhere: a perfect
    calibration (the robot's belief is the truth).
    """

    lateral_std_mm: float = bounded(1.5, 0.0, 50.0, doc="image x (lateral) translation error std")
    axial_std_mm: float = bounded(2.5, 0.0, 50.0, doc="image y (depth) translation error std")
    rotation_std_deg: float = bounded(1.0, 0.0, 45.0, doc="in-plane rotation error std")


@dataclass(frozen=True)
class ProbeMotionConfig:
    """Motion of the probe during an episode: the image frame moves against the robot's.

    Held by hand or carried by breathing, the probe moves while the robot and the tissue stay:
    the whole image shifts, and the robot's calibration (fixed at reset) goes stale by as much.
    A drift at a constant velocity drawn at reset (each component Gaussian) plus a breathing-like
    oscillation (respiration is 0.2-0.33 Hz) with a random phase; offsets start at 0. Off by
    default (all zero): the frame is then rendered as is, without resampling.
    """

    drift_std_mm_s: float = bounded(0.0, 0.0, 10.0, doc="std of the drift velocity per axis")
    breathing_amplitude_mm: tuple[float, float] = bounded(
        (0.0, 0.0), 0.0, 20.0, doc="[lateral, axial] amplitude of the breathing-like motion"
    )
    breathing_frequency_hz: float = bounded(0.25, 0.01, 5.0, doc="breathing: 0.2-0.33 Hz")

    @property
    def moves(self) -> bool:
        return self.drift_std_mm_s > 0.0 or any(a > 0.0 for a in self.breathing_amplitude_mm)


@dataclass(frozen=True)
class TissueMotionConfig:
    """Physiological (respiration-like) motion of the tissue, off by default.

    The tissue mesh's supported edges (the far and side boundaries) are displaced together by
    ``g(t) = A * (sin^2(pi f t + phase) - sin^2(phase))``: the surrounding anatomy moves and
    drags the block, which follows through its own elastic dynamics; the target and the speckle,
    embedded in the mesh, move with it and the frames show it (see
    :func:`needle_gym.physics.tissue.boundary_motion`). The needle stays on the robot's
    axis, so the target drifts off and along it. ``sin^2`` is the Lujan breathing shape (n = 1);
    ``g(0) = 0``: the tissue starts at rest where it was planned. Respiration is 0.2-0.33 Hz;
    the frequency and phase are drawn at each reset (:attr:`frequency_hz` and
    :attr:`phase_deg` hold the episode's).
    """

    amplitude_mm: tuple[float, float] = bounded(
        (0.0, 0.0), -30.0, 30.0, doc="[lateral x, axial y] peak-to-peak boundary displacement"
    )
    frequency_range_hz: tuple[float, float] = bounded(
        (0.2, 0.33), 0.01, 5.0, doc="drawn at reset; respiration 0.2-0.33 Hz"
    )
    frequency_hz: float = bounded(0.25, 0.01, 5.0, doc="the episode's (set at reset)")
    phase_deg: float = bounded(0.0, -360.0, 360.0, doc="the episode's (set at reset)")

    @property
    def moves(self) -> bool:
        return any(a != 0.0 for a in self.amplitude_mm)


@dataclass(frozen=True)
class EnvConfig:
    """The NeedleInsert-v0 task, its spaces, its reward and its per-episode randomization."""

    control_mode: str = bounded("velocity", choices=CONTROL_MODES)
    obs_mode: str = bounded("state", choices=OBS_MODES)
    task: str = bounded("reach", choices=TASKS)
    time_limit_s: float = bounded(20.0, 0.1, 3600.0)
    tolerance_mm: float = bounded(1.0, 0.01, 50.0)
    dwell_s: float = bounded(0.5, 0.0, 60.0, doc="how long the tip must rest on the target")
    rest_speed_mm_s: float = bounded(
        0.5, 0.0, 100.0, doc="the needle counts as at rest below this speed (success needs it)"
    )
    overshoot_limit_mm: float = bounded(5.0, 0.1, 100.0)
    latency_frames: int = bounded(1, 0, 100, doc="frames between capture and observation")
    latency_spread_frames: int = bounded(
        0, 0, 100, doc="each episode's latency is drawn from latency_frames + [0, this]"
    )
    frame_drop_prob: float = bounded(
        0.0, 0.0, 1.0, doc="a frame is lost (nothing localized, the trackers predict)"
    )
    localizer_miss_prob: float = bounded(
        0.0, 0.0, 1.0, doc="the localizer's detection is discarded (a miss on a good frame)"
    )
    false_detection_prob: float = bounded(
        0.0, 0.0, 1.0, doc="a frame's tip detection is replaced by an outlier (a false detection)"
    )
    false_detection_distance_range_mm: tuple[float, float] = bounded(
        (2.0, 10.0), 0.0, 100.0, doc="how far from the true tip a false detection lies"
    )
    image_obs_size_px: tuple[int, int] = bounded(
        (0, 0), 0, 4096, doc="[width, height] of the image observation (0, 0: the frame's own)"
    )
    tip_sensing: str = bounded(
        "image", choices=TIP_SENSING, doc="image: the localizer's tip; oracle: the true tip"
    )
    target_sensing: str = bounded(
        "image", choices=TARGET_SENSING, doc="image: the detector finds the target in the frame"
    )
    sensing: str = bounded(
        "image", choices=SENSING,
        doc="image: the full image loop; surrogate: its fitted error model; oracle: truth + noise",
    )
    surrogate_model: str = "default"  # sensing=surrogate: configs/surrogate/<name>.yaml or a path
    oracle_noise_mm: float = bounded(
        0.0, 0.0, 20.0, doc="sensing=oracle: the tip measurement's Gaussian noise per axis"
    )
    target_noise_mm: float = bounded(
        0.1, 0.0, 10.0, doc="noise of the target at planning, and of target_sensing=truth"
    )
    stage_threads: int = bounded(
        1, 0, 64, doc="OpenCV and BLAS threads set when an env is made; 0: leave them"
    )
    randomize_medium: bool = False
    render_mesh: bool = False  # draw the deformed tissue mesh in render()
    # info["stage_ms"]: wall time per stage. Off by default: timings differ from run to run, so
    # an info holding them breaks "same seed and actions, same infos" (Gymnasium's env checker).
    info_stage_ms: bool = False
    modulus_scale_range: tuple[float, float] = bounded((0.7, 1.3), 0.01, 100.0)
    poisson_range: tuple[float, float] = bounded((0.40, 0.49), 0.0, 0.5, hi_open=True)
    target_depth_range_mm: tuple[float, float] = bounded((15.0, 28.0), 1.0, 200.0)
    target_lateral_range_mm: tuple[float, float] = bounded((-0.4, 0.4), -50.0, 50.0)
    lesion_radius_range_mm: tuple[float, float] = bounded((2.0, 4.0), 0.1, 50.0)
    insertion_angle_range_deg: tuple[float, float] = bounded((15.0, 45.0), 1.0, 179.0)
    reward_progress_per_mm: float = bounded(1.0, 0.0, 1e3)
    reward_overshoot_per_mm: float = bounded(
        0.5, 0.0, 1e3, doc="charged once per mm of new depth past the tolerance zone")
    reward_force_per_n: float = bounded(0.2, 0.0, 1e3)
    reward_jerk: float = bounded(0.05, 0.0, 1e3)
    reward_time_per_s: float = bounded(0.1, 0.0, 1e3)
    reward_success: float = bounded(10.0, 0.0, 1e4)
    reward_failure: float = bounded(10.0, 0.0, 1e4)


@dataclass(frozen=True)
class SimConfig:
    """The whole configuration: one section per stage, plus the medium it was built for."""

    medium: str = bounded("gelatin", choices=MEDIA)
    dt_s: float = bounded(0.05, 1e-5, 1.0)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    tissue: TissueConfig = field(default_factory=TissueConfig)
    needle: NeedleConfig = field(default_factory=NeedleConfig)
    out_of_plane: OutOfPlaneConfig = field(default_factory=OutOfPlaneConfig)
    ultrasound: UltrasoundConfig = field(default_factory=UltrasoundConfig)
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    probe_motion: ProbeMotionConfig = field(default_factory=ProbeMotionConfig)
    tissue_motion: TissueMotionConfig = field(default_factory=TissueMotionConfig)
    target_detector: TargetDetectorConfig = field(default_factory=TargetDetectorConfig)
    env: EnvConfig = field(default_factory=EnvConfig)

    @property
    def max_episode_steps(self) -> int:
        """``env.time_limit_s`` in steps of ``dt_s``, rounded (at least 1).

        The one definition of the time limit in steps: the task truncates an episode that has
        neither succeeded nor failed at this step, and ``gym.make`` gives it to the env's
        ``spec.max_episode_steps``.
        """
        return max(1, round(self.env.time_limit_s / self.dt_s))

    def replace(self, **sections: Mapping[str, Any] | Any) -> SimConfig:
        """A copy with some sections (dicts of fields) or top-level values overridden.

        The overrides are merged and validated as :func:`from_dict` would; the rest, validated
        when this config was built, is kept as it is (an episode's reset replaces a few fields
        of an already validated config).
        """
        changes, rest = {}, {}
        for name, value in sections.items():
            if name in STAGES and isinstance(value, Mapping):  # some fields of a section
                changes[name] = replace_fields(getattr(self, name), value, f"{name}.")
            else:  # top-level values, whole sections, unknown keys: as from_dict has them
                rest[name] = value
        if rest:
            current = {name: to_dict(getattr(self, name)) for name in rest if name in STAGES}
            built = from_dict(merge(current, rest))  # unknown keys and bad values raise here
            changes.update({name: getattr(built, name) for name in rest})
        return dataclasses.replace(self, **changes)


STAGES: dict[str, type] = {
    f.name: f.default_factory  # type: ignore[misc]
    for f in dataclasses.fields(SimConfig)
    if dataclasses.is_dataclass(f.default_factory)
}


def from_dict(values: Mapping[str, Any]) -> SimConfig:
    """Build and validate a full :class:`SimConfig` from a nested mapping."""
    return build_section(SimConfig, values)


# ----------------------------------------------------------------------------- files


@functools.cache
def _package_dir() -> Path:
    """This package's folder (resolved once: every reset reads a config file's path)."""
    return Path(__file__).resolve().parent


def config_dir() -> Path:
    """The folder of YAML configs.

    ``$NEEDLE_GYM_CONFIG_DIR`` if set; else the copy inside an installed wheel
    (``needle_gym/configs``); else the source checkout's top-level ``configs/``.
    """
    env = os.environ.get("NEEDLE_GYM_CONFIG_DIR")
    package = _package_dir()
    installed = package / "configs"
    path = Path(env) if env else installed if installed.is_dir() else package.parent / "configs"
    if not (path / "default.yaml").is_file():
        raise FileNotFoundError(
            f"needle_gym configs not found in {path} (set NEEDLE_GYM_CONFIG_DIR to the folder "
            "holding default.yaml and media/)"
        )
    return path


# parsed YAML by its text: every new env reads the default config and a medium preset per
# medium, and parsing costs far more than reading the text (an env's steps are cheap beside
# it); tests/test_config.py::test_read_yaml_parses_each_text_once_and_hands_out_copies checks it
_YAML_CACHE: dict[str, dict[str, Any]] = {}
# libyaml's safe loader where PyYAML has it (quicker on large files such as the surrogate
# model), else the pure-Python one; both build the same objects: tests/test_config.py::
# test_every_shipped_yaml_reads_as_the_pure_python_safe_loader_reads_it checks it
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def read_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a YAML mapping; a missing file or a non-mapping gives a clear error.

    Each text is parsed once; each call returns its own copy, free to edit."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    text = path.read_text()
    data = _YAML_CACHE.get(text)
    if data is None:
        data = yaml.load(text, Loader=_YAML_LOADER) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at the top level, "
                             f"got {type(data).__name__}")  # fmt: skip
        if len(_YAML_CACHE) >= 256:  # a bound for programs that write many configs
            _YAML_CACHE.clear()
        _YAML_CACHE[text] = data
    return copy.deepcopy(data)


def medium_preset(medium: str) -> dict[str, Any]:
    """The overrides of one of the paper's five media (see ``configs/media``)."""
    if medium not in MEDIA:
        raise ValueError(f"medium={medium!r}: expected one of {', '.join(MEDIA)}")
    return read_yaml(config_dir() / "media" / f"{medium}.yaml")


def load_config(
    medium: str | None = None,
    path: str | os.PathLike[str] | None = None,
    **overrides: Mapping[str, Any] | Any,
) -> SimConfig:
    """Load the configuration: default.yaml < medium preset < ``path`` < keyword overrides.

    Args:
        medium: one of :data:`MEDIA`; ``None`` keeps the default file's medium.
        path: an optional extra YAML file merged after the medium.
        **overrides: per-section dicts (``tissue={...}``) or top-level values (``dt_s=0.02``).

    Raises:
        ValueError: an unknown key, a wrong type or a value out of range (the message names it).
    """
    base = read_yaml(config_dir() / "default.yaml")
    user = read_yaml(path) if path is not None else {}
    chosen = medium or overrides.get("medium") or user.get("medium") or base.get("medium")
    preset = medium_preset(str(chosen)) if chosen is not None else {}
    return from_dict(merge(base, preset, user, overrides, {"medium": chosen}))
