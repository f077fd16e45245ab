"""Training on several scenarios at once: each episode drawn from one of them.

A policy trained on ``default`` alone has never seen the tissue move or the needle leave the
plane; one trained on ``hard`` sees everything at once and learns slowly. A training config
names a list instead, ``env: {scenario: [default, moving_target, misaligned]}``, optionally
with ``scenario_weights``; every reset picks a scenario with the env's seeded generator and
starts that scenario's env on a seed drawn from the same generator, so a seed gives the same
sequence of episodes. The scenarios must share the control mode (a policy acts in one).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

import needle_gym  # noqa: F401  (registers NeedleInsert-v0 in a fresh worker process)
from needle_gym.seeds import draw_seed


class ScenarioMixture(gym.Env):
    """NeedleInsert-v0 episodes drawn from several scenarios.

    Args:
        scenarios: Scenario names or YAML paths (at least one).
        scenario_weights: Their probabilities (normalized; equal by default).
        **env_kwargs: The other ``gym.make("NeedleInsert-v0", ...)`` keyword arguments, the
            same for every scenario.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, scenarios: Sequence[str], scenario_weights: Sequence[float] | None = None,
                 **env_kwargs: Any) -> None:  # fmt: skip
        if isinstance(scenarios, str) or not scenarios:
            raise ValueError(f"scenarios={scenarios!r}: expected a non-empty list of names")
        weights = (
            np.ones(len(scenarios))
            if scenario_weights is None
            else np.asarray(scenario_weights, dtype=float)
        )
        if weights.shape != (len(scenarios),) or not np.all(weights >= 0) or weights.sum() <= 0:
            raise ValueError(f"scenario_weights={scenario_weights!r}: expected one non-negative "
                             f"weight per scenario ({len(scenarios)}), not all zero")  # fmt: skip
        self.names = [str(s) for s in scenarios]
        self.weights = weights / weights.sum()
        self.envs = [gym.make("NeedleInsert-v0", scenario=s, **env_kwargs) for s in self.names]
        modes = {str(e.unwrapped.base_config.env.control_mode) for e in self.envs}
        if len(modes) > 1:
            raise ValueError(f"scenarios {self.names} mix control modes {sorted(modes)}: a "
                             "policy acts in one")  # fmt: skip
        first = self.envs[0]
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.render_mode = first.render_mode
        self.active = first

    @property
    def base_config(self) -> Any:
        """The active scenario's config (the trainer reads its control mode)."""
        return self.active.unwrapped.base_config

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        index = int(self.np_random.choice(len(self.envs), p=self.weights))
        self.active = self.envs[index]
        obs, info = self.active.reset(seed=draw_seed(self.np_random, "train"), options=options)
        return obs, {**info, "scenario": self.names[index]}

    def step(self, action: Any):
        return self.active.step(action)

    def render(self) -> Any:
        return self.active.render()

    def close(self) -> None:
        for env in self.envs:
            env.close()


def make_training_env(**env_kwargs: Any) -> gym.Env:
    """``gym.make("NeedleInsert-v0", **env_kwargs)``, or a :class:`ScenarioMixture` when
    ``scenario`` is a list."""
    scenario = env_kwargs.get("scenario")
    if isinstance(scenario, list | tuple):
        rest = {k: v for k, v in env_kwargs.items() if k != "scenario"}
        return ScenarioMixture(list(scenario), **rest)
    if "scenario_weights" in env_kwargs:
        raise ValueError("scenario_weights needs a list of scenarios")
    return gym.make("NeedleInsert-v0", **env_kwargs)
