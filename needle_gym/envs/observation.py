"""The observation: names, units, bounds, where each entry comes from, and its assembly.

One table (:data:`STATE_ENTRIES`) defines the state vector; the space (:func:`space`), the
assembly (:func:`observe`) and the env card's table (:func:`table`) are all made from it, so
they cannot drift apart. Agents index observations by name (:data:`OBS_INDEX`).

Sources: ``image`` entries come from the localizer and the Kalman tracker and arrive
``latency_frames`` late; ``encoder`` entries are the robot's own, current; ``robot`` entries
are its plan (entry point and axis) mapped into the image through its calibration, which is
off by the error drawn at reset; ``task`` entries are the task's phase. Nothing in the
observation is ground truth: the target comes from the target detector and its tracker
(``env.target_sensing="image"``, the default), started where the target was marked at planning;
``"truth"`` gives the true target plus ``env.target_noise_mm`` of noise instead.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from gymnasium import spaces

from needle_gym.io import rst_table

MAX_FRAMES_SINCE = 100


@dataclass(frozen=True)
class Entry:
    """One entry of the state vector."""

    name: str
    unit: str
    low: float
    high: float
    source: str  # "image", "encoder" or "task"
    meaning: str


STATE_ENTRIES: tuple[Entry, ...] = (
    Entry("tip_x_mm", "mm", -200, 200, "image",
          "Kalman estimate of the tip, image frame (x right)"),
    Entry("tip_y_mm", "mm", -200, 200, "image", "Kalman estimate of the tip (y down, depth)"),
    Entry("tip_vx_mm_s", "mm/s", -500, 500, "image", "Kalman estimate of the tip velocity, x"),
    Entry("tip_vy_mm_s", "mm/s", -500, 500, "image", "Kalman estimate of the tip velocity, y"),
    Entry("target_x_mm", "mm", -200, 200, "image", "the target as seen (with target_noise_mm)"),
    Entry("target_y_mm", "mm", -200, 200, "image", "the target as seen, y"),
    Entry("target_detected", "0 or 1", 0, 1, "image", "the target detector found it this frame"),
    Entry("depth_mm", "mm", -200, 200, "encoder", "insertion depth from the robot's encoder"),
    Entry("speed_mm_s", "mm/s", -1000, 1000, "encoder", "insertion speed from the encoder"),
    Entry("planned_entry_x_mm", "mm", -200, 200, "robot",
          "the robot's entry point in the image, through its calibration"),
    Entry("planned_entry_y_mm", "mm", -200, 200, "robot", "the same, y"),
    Entry("planned_angle_deg", "deg", 0, 180, "robot",
          "the robot's planned insertion angle in the image, through its calibration"),
    Entry("detected", "0 or 1", 0, 1, "image",
          "the tip was measured in this frame (the localizer found the needle)"),
    Entry("frames_since_detection", "frames", 0, MAX_FRAMES_SINCE, "image",
          f"0 when detected now (capped at {MAX_FRAMES_SINCE})"),
    Entry("angle_deg", "deg", 0, 180, "image",
          "estimated insertion angle (the planned one until seen)"),
    Entry("retracting", "0 or 1", 0, 1, "task", "insert_retract task: the dwell is done, go back"),
)  # fmt: skip

OBS_NAMES = tuple(e.name for e in STATE_ENTRIES)
OBS_INDEX = {name: i for i, name in enumerate(OBS_NAMES)}
OBS_LOW = np.array([e.low for e in STATE_ENTRIES], np.float32)
OBS_HIGH = np.array([e.high for e in STATE_ENTRIES], np.float32)
# the bounds in float64, as np.clip(float64, float32 bounds) takes them (read-only)
_LOW64, _HIGH64 = OBS_LOW.astype(np.float64), OBS_HIGH.astype(np.float64)
_LOW64.flags.writeable = _HIGH64.flags.writeable = False
# The image entries, in the order a sensing reading holds them (see Episode.reading).
IMAGE_NAMES = tuple(e.name for e in STATE_ENTRIES if e.source == "image")
CURRENT_NAMES = tuple(e.name for e in STATE_ENTRIES if e.source != "image")


def state_space() -> spaces.Box:
    return spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)


def image_shape(frame_shape: tuple[int, int], size_px: Sequence[int]) -> tuple[int, int]:
    """(height, width) of the image observation: ``size_px`` = [width, height], or the frame's.

    Raises:
        ValueError: only one of width and height is 0.
    """
    width, height = (int(v) for v in size_px)
    if (width == 0) != (height == 0):
        raise ValueError(
            f"env.image_obs_size_px={list(size_px)!r}: expected [width, height], both positive, "
            "or [0, 0] for the frame's own size"
        )
    return (int(frame_shape[0]), int(frame_shape[1])) if width == 0 else (height, width)


def image_observation(frame: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The frame as the image observation (H, W, 1): resized to ``shape`` by area averaging.

    Area averaging keeps the speckle's mean brightness, where nearest-neighbour sampling would
    alias it. At the frame's own size this is a view, not a copy.
    """
    if frame.shape[:2] != shape:
        frame = cv2.resize(frame, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
    return frame[:, :, None]


def space(obs_mode: str, image_shape: tuple[int, int]) -> spaces.Space:
    """The observation space of ``obs_mode`` (``state``, ``image`` or ``both``).

    ``image_shape`` is the image observation's (height, width) (see :func:`image_shape`).
    """
    image = spaces.Box(0, 255, (*image_shape, 1), dtype=np.uint8)
    if obs_mode == "state":
        return state_space()
    if obs_mode == "image":
        return image
    return spaces.Dict({"state": state_space(), "image": image})


def state_vector(image_reading: Mapping[str, float], now: Mapping[str, float]) -> np.ndarray:
    """The state vector from a (delayed) image reading and the current non-image entries.

    ``image_reading`` holds the :data:`IMAGE_NAMES` entries, ``now`` the others
    (:data:`CURRENT_NAMES`: the encoder, the robot's plan, the task), each by name. Every entry
    is finite (a NaN would become 0) and clipped to its bounds.

    Raises:
        KeyError: an entry is missing.
    """
    values = {**image_reading, **now}
    raw = [values[name] for name in OBS_NAMES]
    if not all(map(math.isfinite, raw)):  # belt and braces: a NaN or inf becomes 0
        raw = [v if math.isfinite(v) else 0.0 for v in raw]
    # equals np.clip(np.nan_to_num(raw, nan=0, posinf=0, neginf=0), OBS_LOW, OBS_HIGH) as float32
    # without np.clip's overhead on a short vector (every step makes one); tests/test_env.py::
    # test_state_vector_zeroes_non_finite_entries_and_clips_to_the_bounds checks it
    return np.minimum(np.maximum(np.array(raw, dtype=np.float64), _LOW64), _HIGH64).astype(
        np.float32)  # fmt: skip


def observe(
    obs_mode: str,
    image_reading: Mapping[str, float],
    frame: np.ndarray | None,
    now: Mapping[str, float],
) -> np.ndarray | dict[str, np.ndarray]:
    """The observation of ``obs_mode``; ``frame`` is the (delayed) image observation (H, W, 1).

    The image is copied: the queue may hand the same frame out twice (at the start, with the
    latency), and an agent may keep what it was given.
    """
    if obs_mode == "image":
        return frame.copy()
    state = state_vector(image_reading, now)
    if obs_mode == "state":
        return state
    return {"state": state, "image": frame.copy()}


def table() -> str:
    """The state observation's table (reStructuredText), for the env card."""
    rows = [(str(i), e.name, e.unit, e.source, e.meaning) for i, e in enumerate(STATE_ENTRIES)]
    return rst_table(("index", "name", "unit", "source", "meaning"), rows)
