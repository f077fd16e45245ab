"""The task of NeedleInsert-v0: phases, success, failure and its cause, reward, termination.

Everything here reads the ground truth (true tip, true target, the needle force) and one
config, the episode's. The episode (:mod:`needle_gym.envs.episode`) simulates and senses; the
task judges. Kept free of the stages so that a reward can be checked by hand:
:meth:`Task.update` takes plain numbers.

Phases: ``insert`` (reach the target and hold the tip there: within ``tolerance_mm`` of it and
at rest, slower than ``rest_speed_mm_s``, for ``dwell_s``; a tip that passes through the zone
does not count, so a blind constant speed cannot succeed); for ``task="insert_retract"`` then
``retract`` (back to within ``tolerance_mm`` of the entry, the paper's simulation study).
Failure, checked every step: the needle force beyond the tissue's damage limit
(``force_limit``), the tip more than ``overshoot_limit_mm`` past the target along the axis
(``overshoot``), the tip beyond the tissue ROI (``left_roi``).

Reward: the progress toward the goal (mm closed this step), the success and failure bonuses,
and running costs (excess force, jerk, time). Overshoot is charged once per millimetre of new
depth past the tolerance zone (the episode's deepest overshoot beyond ``tolerance_mm``), not
every step spent past the target: a penalty on the level, paid each step, outweighed the success
bonus (a needle resting 1 mm past a pushed target for 400 steps paid -200 against +10), so the
return's optimum was to stop short of the target and never succeed. Going past the target
already costs its progress, and coming back earns it again.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from needle_gym.config import SimConfig
from needle_gym.geometry import vector_norm

FAILURE_CAUSES = ("force_limit", "overshoot", "left_roi")
REWARD_TERMS = ("progress", "overshoot", "force", "jerk", "time", "success", "failure")
# Raised whenever the reward's definition changes: a policy records the version it was trained
# on, and one trained on another reward is not this env's policy (tests/agents).
REWARD_VERSION = 2
# The force penalty starts at this fraction of the tissue's damage limit: a comfort band that
# warns before the failure.
FORCE_COMFORT_FRACTION = 0.5


class Task:
    """The task's state over one episode, updated once per physics step.

    Args:
        cfg: the episode's config (its ``env`` section holds the task's settings).
        entry_mm: where the needle enters the tissue (image frame, mm).
        axis: unit vector of the insertion axis.
        roi_length_mm: length of the tissue ROI along the axis (leaving it fails).
        target_mm: the target at the start of the episode.
    """

    def __init__(
        self,
        cfg: SimConfig,
        entry_mm: np.ndarray,
        axis: np.ndarray,
        roi_length_mm: float,
        target_mm: np.ndarray,
    ) -> None:
        self.env = cfg.env
        self.dt_s = cfg.dt_s
        self.damage_force_n = cfg.tissue.damage_force_n
        self.entry_mm = np.asarray(entry_mm, dtype=float)
        self.axis = np.asarray(axis, dtype=float)
        self.roi_length_mm = float(roi_length_mm)
        self.dwell_needed = max(1, round(self.env.dwell_s / self.dt_s))
        self.max_steps = cfg.max_episode_steps
        self.phase = "insert"
        self.dwell_steps = 0
        self.success = False
        self.failure: str | None = None
        self.last_action = 0.0
        self.action_change = 0.0
        self.progress_mm = 0.0
        self.overshoot_mm = float((self.entry_mm - target_mm) @ self.axis)
        self.deepest_overshoot_mm = 0.0  # beyond the tolerance zone, over the episode
        self.new_overshoot_mm = 0.0  # how much deeper this step went
        self.excess_force_n = -FORCE_COMFORT_FRACTION * self.damage_force_n
        self.time_s = 0.0
        self.at_rest = True
        self._last_distance = self._goal_distance(self.entry_mm, target_mm)

    @property
    def retracting(self) -> bool:
        return self.phase == "retract"

    def _goal_distance(self, tip_mm: np.ndarray, target_mm: np.ndarray) -> float:
        goal = target_mm if self.phase == "insert" else self.entry_mm
        return vector_norm(tip_mm - goal)

    def update(
        self,
        *,
        tip_mm: np.ndarray,
        target_mm: np.ndarray,
        depth_mm: float,
        speed_mm_s: float,
        applied_force_n: float,
        action: float,
        time_s: float,
    ) -> None:
        """Judge one physics step from the truth after it and the action that drove it."""
        self.time_s = float(time_s)
        self.at_rest = abs(speed_mm_s) <= self.env.rest_speed_mm_s
        self.action_change, self.last_action = action - self.last_action, action
        distance = self._goal_distance(tip_mm, target_mm)
        self.progress_mm, self._last_distance = self._last_distance - distance, distance
        self.overshoot_mm = float((tip_mm - target_mm) @ self.axis)
        beyond = max(0.0, self.overshoot_mm - self.env.tolerance_mm)
        self.new_overshoot_mm = max(0.0, beyond - self.deepest_overshoot_mm)
        self.deepest_overshoot_mm += self.new_overshoot_mm
        self.excess_force_n = abs(applied_force_n) - FORCE_COMFORT_FRACTION * self.damage_force_n
        if abs(applied_force_n) > self.damage_force_n:
            self.failure = "force_limit"
        elif self.overshoot_mm > self.env.overshoot_limit_mm:
            self.failure = "overshoot"
        elif depth_mm > self.roi_length_mm:
            self.failure = "left_roi"
        if self.phase == "insert":
            near = distance <= self.env.tolerance_mm  # inserting, the goal is the target
            self.dwell_steps = self.dwell_steps + 1 if near and self.at_rest else 0
            if self.dwell_steps >= self.dwell_needed:
                if self.env.task == "reach":
                    self.success = True
                else:
                    self.phase = "retract"
                    self._last_distance = self._goal_distance(tip_mm, target_mm)
        elif depth_mm <= self.env.tolerance_mm:  # back at the entry
            self.success = True
        if self.failure is not None:
            self.success = False

    def reward(self) -> tuple[float, dict[str, float]]:
        """The step's reward and its terms (:data:`REWARD_TERMS`, which add up to it)."""
        env = self.env
        terms = {
            "progress": env.reward_progress_per_mm * self.progress_mm,
            "overshoot": -env.reward_overshoot_per_mm * self.new_overshoot_mm,
            "force": -env.reward_force_per_n * max(0.0, self.excess_force_n),
            "jerk": -env.reward_jerk * self.action_change**2,
            "time": -env.reward_time_per_s * self.dt_s,
            "success": env.reward_success if self.success else 0.0,
            "failure": -env.reward_failure if self.failure else 0.0,
        }
        return float(sum(terms.values())), terms

    @property
    def terminated(self) -> bool:
        """Success or failure: the episode is over."""
        return self.success or self.failure is not None

    @property
    def truncated(self) -> bool:
        """The time limit ran out before the task ended: step ``max_steps`` has been judged.

        ``time_s`` is the physics' sum of steps of ``dt_s``, off from ``k * dt_s`` by rounding
        only, so comparing it with half a step before ``max_steps * dt_s`` counts steps exactly.
        """
        return not self.terminated and self.time_s >= (self.max_steps - 0.5) * self.dt_s

    def info(self) -> dict[str, Any]:
        return {"at_rest": self.at_rest, "phase": self.phase, "is_success": bool(self.success),
                "failure": self.failure}
