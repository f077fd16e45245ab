"""Residual policies: the env as a policy sees it when it learns a correction to a controller.

Residual learning (Johannink et al. 2019, Silver et al. 2018) starts from what a base controller
(:data:`RESIDUAL_BASES`) already does; :func:`wrap_for_policy` stacks the residual wrapper and the
feature set (:mod:`.features`) in the order the policy needs.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from needle_gym_agents.dwell import DwellAgent
from needle_gym_agents.features import PolicyFeatures
from needle_gym_agents.pd import PDAgent

RESIDUAL_BASES = ("pd", "dwell")  # controllers a policy may learn a correction to


def base_agent(name: str, control_mode: str) -> Any:
    """The base controller a residual policy corrects (``pd``: the PD baseline; ``dwell``: PD
    that waits where a breathing target dwells, velocity control, stateful)."""
    if name not in RESIDUAL_BASES:
        raise ValueError(f"residual={name!r}: expected null or one of {', '.join(RESIDUAL_BASES)}")
    if name == "dwell":
        return DwellAgent.from_config(control_mode)
    return PDAgent.from_config(control_mode)


def reset_base(base: Any) -> None:
    """Start an episode for a stateful base controller (one with ``reset()``)."""
    if callable(getattr(base, "reset", None)):
        base.reset()


def residual_action(base: Any, observation: Any, correction: Any) -> np.ndarray:
    """The base controller's action on the raw observation plus the policy's correction."""
    action = base.predict(observation, deterministic=True)[0]
    return np.clip(np.asarray(action) + np.asarray(correction), -1.0, 1.0).astype(np.float32)


class ResidualOnBase(gym.Wrapper):
    """The env as a residual policy sees it: its action is added to the base controller's.

    Residual learning (Johannink et al. 2019, Silver et al. 2018) starts from what PD already
    does and learns the corrections: ease off when the image and the encoder disagree, push on
    through a stall. The base acts on the raw observation; wrap features outside this wrapper.
    """

    def __init__(self, env: gym.Env, base: str) -> None:
        super().__init__(env)
        control_mode = str(env.get_wrapper_attr("base_config").env.control_mode)
        self.base = base_agent(base, control_mode)
        self._last_obs: Any = None

    def reset(self, **kwargs: Any):
        reset_base(self.base)
        obs, info = self.env.reset(**kwargs)
        self._last_obs = obs
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(
            residual_action(self.base, self._last_obs, action)
        )
        self._last_obs = obs
        return obs, reward, terminated, truncated, info


def wrap_for_policy(env: gym.Env, features: str | None = None,
                    residual: str | None = None) -> gym.Env:  # fmt: skip
    """The training env as the policy sees it: residual on a base, then features."""
    if residual is not None:
        env = ResidualOnBase(env, residual)
    return PolicyFeatures(env, features) if features is not None else env
