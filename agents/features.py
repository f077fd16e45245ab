"""Observation features for learned policies: the state vector plus the errors PD acts on.

An MLP can learn ``(target - tip) . axis`` from raw coordinates, but it spends most of a short
training run doing so. ``relative`` appends what a controller reasons with, all computed from
the observation alone (never the truth):

- the image's along-axis and lateral error (target minus the Kalman tip, on the estimated axis),
  and the tip's speed along it;
- the encoder's along-axis error: the target's distance from the planned entry along the planned
  axis minus the encoder depth (off by the calibration error, but blind to the image's faults);
- their disagreement, which is large when the localizer took the plane crossing for the tip;
- the retraction goal (minus the depth) and how stale the image is (frames since detection / 100).

``motion`` adds what a moving target needs, from the episode's own history of observations
(a :class:`Featurizer` keeps it; :meth:`Featurizer.reset` at every episode start): a breathing
target dwells at the two ends of its travel along the axis, where it is still, so the features
are the smoothed seen target's shallowest and deepest along-axis positions over the last breath
(:data:`BREATH_S`) while the needle was farther than :data:`NEAR_MM` from it (closer, its echo
drags the lesion's seen centre), each minus the tip (``dwell_*_error_mm``), the lateral offset
there (``dwell_*_lateral_mm``), the target's speed along the axis (of the smoothed positions:
it lags by :data:`SMOOTH_S`), and how much of a breath has been seen. Without motion both ends
are the target itself.

A policy records its feature set in its metadata (``features``); a :class:`Featurizer` of that
name makes the same features at evaluation, so a shipped policy sees what it was trained on.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from needle_gym.envs.observation import MAX_FRAMES_SINCE, OBS_NAMES
from needle_gym.envs.observation import OBS_INDEX as IDX
from needle_gym.geometry import axis_direction

RELATIVE_NAMES = (
    "image_error_along_mm", "image_error_lateral_mm", "tip_rate_along_mm_s",
    "encoder_error_along_mm", "image_minus_encoder_mm", "retract_error_mm", "staleness",
)  # fmt: skip


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def relative(obs: np.ndarray) -> np.ndarray:
    """The state vector with :data:`RELATIVE_NAMES` appended; ``obs`` is (n, len(OBS_NAMES))."""
    axis = axis_direction(obs[:, IDX["angle_deg"]])
    planned_axis = axis_direction(obs[:, IDX["planned_angle_deg"]])
    tip = obs[:, [IDX["tip_x_mm"], IDX["tip_y_mm"]]]
    target = obs[:, [IDX["target_x_mm"], IDX["target_y_mm"]]]
    entry = obs[:, [IDX["planned_entry_x_mm"], IDX["planned_entry_y_mm"]]]
    velocity = obs[:, [IDX["tip_vx_mm_s"], IDX["tip_vy_mm_s"]]]
    image_error = np.einsum("ij,ij->i", target - tip, axis)
    encoder_error = np.einsum("ij,ij->i", target - entry, planned_axis) - obs[:, IDX["depth_mm"]]
    extra = np.stack([
        image_error,
        _cross(axis, target - tip),
        np.einsum("ij,ij->i", velocity, axis),
        encoder_error,
        image_error - encoder_error,
        -obs[:, IDX["depth_mm"]],
        obs[:, IDX["frames_since_detection"]] / MAX_FRAMES_SINCE,
    ], axis=1)  # fmt: skip
    return np.concatenate([obs, extra], axis=1)


MOTION_NAMES = (
    "dwell_shallow_error_mm", "dwell_shallow_lateral_mm", "dwell_deep_error_mm",
    "dwell_deep_lateral_mm", "target_rate_along_mm_s", "breath_seen",
)  # fmt: skip
BREATH_S = 5.5  # longer than one breath (0.2-0.33 Hz: 3-5 s)
SMOOTH_S = 0.5  # the seen target's noise averaged out over this long
STEP_S = 0.05  # the env's step (dt_s): the history's clock
# the history stops while the seen target is this close to the tip (a rule parking the tip at
# the dwell end won 0.57 of 30 image-loop moving_target episodes with the whole history, 11 of
# 12 with the history from farther than this; PD 0.43 of the 30)
NEAR_MM = 3.0


class Featurizer:
    """Features of one observation stream (one env): stateless sets are a function of the
    observation; ``motion`` also keeps the episode's history (call :meth:`reset` at its start)."""

    def __init__(self, name: str | None, step_s: float = STEP_S) -> None:
        check_features(name)
        self.name = name
        self._n = max(1, int(round(BREATH_S / step_s)))
        self._k = max(1, int(round(SMOOTH_S / step_s)))
        self._step_s = step_s
        self.reset()

    @property
    def stateful(self) -> bool:
        """Whether the features keep a history (and so follow one env, one observation at a
        time)."""
        return self.name == "motion"

    def reset(self) -> None:
        """Forget the history: a new episode starts."""
        self._along: deque[float] = deque(maxlen=self._n + self._k)  # the target along the axis
        self._lateral: deque[float] = deque(maxlen=self._n + self._k)

    def __call__(self, observation: Any) -> np.ndarray:
        """The features of one observation (or, for stateless sets, of a batch)."""
        if self.name != "motion":
            return transform(self.name, observation)
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape != (len(OBS_NAMES),):
            raise ValueError(f"features 'motion' follow one env's observations one at a time "
                             f"(shape ({len(OBS_NAMES)},)), got shape {obs.shape}")  # fmt: skip
        rel = relative(obs[None])[0]
        return np.concatenate([rel, self._motion(rel)]).astype(np.float32)

    def _motion(self, rel: np.ndarray) -> np.ndarray:
        r = {name: rel[len(OBS_NAMES) + i] for i, name in enumerate(RELATIVE_NAMES)}
        # positions along the planned axis (fixed in the episode), in the image: the target's
        # own, so neither the tip's motion nor its estimate enter the history
        axis = axis_direction(rel[IDX["planned_angle_deg"]])
        tip = axis @ rel[[IDX["tip_x_mm"], IDX["tip_y_mm"]]]
        target = axis @ rel[[IDX["target_x_mm"], IDX["target_y_mm"]]]
        # only while the needle is far from the target: near it, the needle's echo in the
        # lesion drags the lesion's seen centre
        near = np.hypot(r["image_error_along_mm"], r["image_error_lateral_mm"]) < NEAR_MM
        if not near or not self._along:
            self._along.append(target)
            self._lateral.append(r["image_error_lateral_mm"])
        along, lateral = _smooth(self._along, self._k), _smooth(self._lateral, self._k)
        lo, hi = int(np.argmin(along)), int(np.argmax(along))
        back = min(self._k, along.size - 1)
        rate = (along[-1] - along[-1 - back]) / (back * self._step_s) if back else 0.0
        seen = min(1.0, len(self._along) / self._n)
        return np.array([along[lo] - tip, lateral[lo], along[hi] - tip, lateral[hi], rate,
                         seen])  # fmt: skip


def _smooth(values: deque[float], k: int) -> np.ndarray:
    """Moving means over ``k`` samples (the raw values while fewer have come)."""
    v = np.asarray(values, dtype=np.float64)
    return np.convolve(v, np.ones(k) / k, "valid") if v.size >= k else v


def _stateful(name: str) -> Callable[[np.ndarray], np.ndarray]:
    def refuse(obs: np.ndarray) -> np.ndarray:
        raise ValueError(f"features {name!r} keep an episode's history: use "
                         "Featurizer(name), one per env, reset at each episode")  # fmt: skip
    return refuse


FEATURES: dict[str, tuple[Callable[[np.ndarray], np.ndarray], tuple[str, ...]]] = {
    "relative": (relative, OBS_NAMES + RELATIVE_NAMES),
    "motion": (_stateful("motion"), OBS_NAMES + RELATIVE_NAMES + MOTION_NAMES),
}


def check_features(name: str | None) -> None:
    """Raise a clear error for an unknown feature set (None: the raw state vector)."""
    if name is not None and name not in FEATURES:
        raise ValueError(f"features={name!r}: expected null or one of {', '.join(FEATURES)}")


def transform(name: str | None, observation: Any) -> np.ndarray:
    """The features ``name`` of one observation or a batch (None: the observation itself)."""
    obs = np.asarray(observation, dtype=np.float64)
    if name is None:
        return obs.astype(np.float32)
    check_features(name)
    if obs.shape[-1] != len(OBS_NAMES):
        raise ValueError(f"features {name!r} need the state observation ({len(OBS_NAMES)} "
                         f"values), got shape {obs.shape}")  # fmt: skip
    single = obs.ndim == 1
    out = FEATURES[name][0](obs[None] if single else obs).astype(np.float32)
    return out[0] if single else out


class PolicyFeatures(gym.ObservationWrapper):
    """The env with its state observation replaced by the feature set ``name``."""

    def __init__(self, env: gym.Env, name: str) -> None:
        super().__init__(env)
        self.name = name
        self.featurizer = Featurizer(name, float(env.get_wrapper_attr("base_config").dt_s))
        size = len(FEATURES[name][1])
        # the derived entries are differences of bounded ones: bounds of the raw scale suffice
        self.observation_space = gym.spaces.Box(-1e4, 1e4, shape=(size,), dtype=np.float32)

    def reset(self, **kwargs: Any):
        self.featurizer.reset()
        return super().reset(**kwargs)

    def observation(self, observation: Any) -> np.ndarray:
        return self.featurizer(observation)
