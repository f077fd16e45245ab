"""Residual policies: the env as a policy sees it when it learns a correction to a controller.

Residual learning (Johannink et al. 2019, Silver et al. 2018) starts from what a base controller
(:data:`RESIDUAL_BASES`) already does; :func:`wrap_for_policy` stacks the residual wrapper and the
feature set (:mod:`.features`) in the order the policy needs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from needle_gym_agents.dwell import DwellAgent
from needle_gym_agents.features import PolicyFeatures
from needle_gym_agents.pd import PDAgent
from needle_gym_agents.tuned import MIXTURES, build_controller, load_tuned, pick, tuned_agent

# controllers a policy may learn a correction to; mode_classical is the classical ladder's pick
# tuned on the control mode's training mixture (needle-gym tune-classical), the per-mode rival
RESIDUAL_BASES = ("pd", "dwell", "mode_classical")


def base_agent(name: str, control_mode: str, spec: Mapping[str, Any] | None = None) -> Any:
    """The base controller a residual policy corrects (``pd``: the PD baseline; ``dwell``: PD
    that waits where a breathing target dwells, velocity control, stateful;
    ``mode_classical``: the tuned pick of the mode's mixture).

    ``spec`` (:func:`base_spec`, from a policy's metadata) rebuilds the very controller the
    policy was trained on, whatever the tuned files say today.
    """
    if name not in RESIDUAL_BASES:
        raise ValueError(f"residual={name!r}: expected null or one of {', '.join(RESIDUAL_BASES)}")
    if spec is not None:
        return build_controller(spec["controller"], control_mode, spec["gains"])
    if name == "dwell":
        return DwellAgent.from_config(control_mode)
    if name == "mode_classical":
        target = MIXTURES[control_mode]
        return tuned_agent(target, pick(target, "best_classical"), control_mode)
    return PDAgent.from_config(control_mode)


def base_spec(name: str | None, control_mode: str) -> dict[str, Any] | None:
    """What a policy's metadata records of a tuned base (its controller, gains and the target
    they were tuned on), so that loading it rebuilds that controller; None for the others."""
    if name != "mode_classical":
        return None
    target = MIXTURES[control_mode]
    controller = pick(target, "best_classical")
    return {"target": target, "controller": controller,
            "gains": dict(load_tuned(target)["controllers"][controller]["gains"])}  # fmt: skip


def reset_base(base: Any) -> None:
    """Start an episode for a stateful base controller (one with ``reset()``)."""
    if callable(getattr(base, "reset", None)):
        base.reset()


def residual_action(base: Any, observation: Any, correction: Any,
                    scale: float = 1.0) -> np.ndarray:  # fmt: skip
    """The base controller's action on the raw observation plus the policy's correction, times
    ``scale`` (the share of the action range a correction can span)."""
    action = base.predict(observation, deterministic=True)[0]
    return np.clip(np.asarray(action) + scale * np.asarray(correction), -1.0,
                   1.0).astype(np.float32)  # fmt: skip


def check_residual_scale(scale: Any) -> float:
    """``scale`` as a float in (0, 1], or a ValueError that says so."""
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0.0 < scale <= 1.0:
        raise ValueError(f"residual_scale={scale!r}: expected a number in (0, 1]")
    return float(scale)


class ResidualOnBase(gym.Wrapper):
    """The env as a residual policy sees it: its action is added to the base controller's.

    Residual learning (Johannink et al. 2019, Silver et al. 2018) starts from what PD already
    does and learns the corrections: ease off when the image and the encoder disagree, push on
    through a stall. The base acts on the raw observation; wrap features outside this wrapper.
    """

    def __init__(self, env: gym.Env, base: str, scale: float = 1.0) -> None:
        super().__init__(env)
        control_mode = str(env.get_wrapper_attr("base_config").env.control_mode)
        self.base = base_agent(base, control_mode)
        self.scale = check_residual_scale(scale)
        self._last_obs: Any = None

    def reset(self, **kwargs: Any):
        reset_base(self.base)
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(
            residual_action(self.base, self._last_obs, action, self.scale)
        )
        self._last_obs = obs
        return obs, reward, terminated, truncated, info


def wrap_for_policy(env: gym.Env, features: str | None = None, residual: str | None = None,
                    residual_scale: float = 1.0) -> gym.Env:  # fmt: skip
    """The training env as the policy sees it: residual on a base, then features."""
    if residual is not None:
        env = ResidualOnBase(env, residual, residual_scale)
    return PolicyFeatures(env, features) if features is not None else env
