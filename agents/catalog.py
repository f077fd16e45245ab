"""The project's agents as registry factories (:mod:`needle_gym.registry`).

The distribution registers each under its name in the entry-point group ``needle_gym.agents``
(pyproject.toml), so that ``make_agent("pd", "velocity")`` finds :data:`PD` here:

- ``pd``: the PD baseline (:mod:`.pd`); ``encoder_only``: the PD law on the encoder's idea of
  the tip, never the needle in the image (:mod:`.encoder_only`); ``dwell``: PD that waits where
  a breathing target dwells, velocity control (:mod:`.dwell`); ``constant:VALUE``: the same
  action every step (:mod:`.constant`); ``explore``: PD plus random, correlated actions
  (:mod:`.explore`);
- ``pid``: PID with anti-windup, both modes (:mod:`.pid`); ``tuned:TARGET:CONTROLLER``,
  ``best_classical``, ``upper_bound`` and ``mode_classical``: the classical ladder with its
  tuned gains (:mod:`.tuned`);
- ``ppo``, ``sac``, ``dagger``: the policies shipped in ``models/``, the one of the scenario's
  control mode; ``ppo_force`` and the like name one (:mod:`.shipped`; ``dagger`` imitated the
  dwell rule, velocity only); ``sb3:PATH.zip``: a policy saved by ``needle-gym train``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from needle_gym.config import CONTROL_MODES
from needle_gym.registry import AgentFactory
from needle_gym_agents.constant import ConstantAgent
from needle_gym_agents.dwell import DwellAgent
from needle_gym_agents.encoder_only import EncoderOnlyAgent
from needle_gym_agents.explore import ExploreAgent
from needle_gym_agents.pd import PDAgent
from needle_gym_agents.pid import PIDAgent
from needle_gym_agents.sb3 import load
from needle_gym_agents.shipped import (
    IMITATED,
    shipped_members,
    shipped_modes,
    shipped_policy,
    split_name,
)
from needle_gym_agents.tuned import (
    pick_factory,
    resolve_mode_pick,
    resolve_pick,
    tuned_category,
    tuned_factory,
    tuned_modes,
)


def saved_policy(path: str, control_mode: str) -> Any:
    """The policy saved at ``path``, for a scenario in ``control_mode``.

    Raises:
        ValueError: it was trained in another control mode.
    """
    model, meta = load(path)
    trained_mode = meta["env"].get("control_mode", "velocity")
    if trained_mode != control_mode:
        raise ValueError(f"{path} was trained with control_mode={trained_mode!r}, the "
                         f"scenario is in {control_mode!r}")  # fmt: skip
    return model


def _constant(name: str, control_mode: str) -> ConstantAgent:
    value = name.partition(":")[2]
    try:
        return ConstantAgent(float(value))
    except ValueError as exc:
        raise ValueError(f"agent {name!r}: expected constant:VALUE ({exc})") from None


def _saved_modes(name: str) -> tuple[str, ...] | None:
    meta = Path(name.partition(":")[2]).with_suffix(".json")
    if not meta.is_file():
        return None  # building it says what is missing
    return (json.loads(meta.read_text())["env"].get("control_mode", "velocity"),)


def _shipped_category(name: str) -> str:
    return "imitation" if split_name(name.partition(":")[0])[0] == IMITATED else "rl"


def _saved_category(name: str) -> str:
    meta = Path(name.partition(":")[2]).with_suffix(".json")
    if meta.is_file() and json.loads(meta.read_text()).get("imitation"):
        return "imitation"
    return "rl"


PD = AgentFactory(lambda name, mode: PDAgent.from_config(mode), category="classical")
PID = AgentFactory(lambda name, mode: PIDAgent.from_config(mode), category="classical")
ENCODER_ONLY = AgentFactory(lambda name, mode: EncoderOnlyAgent.from_config(mode),
                            category="ablation")  # fmt: skip
DWELL = AgentFactory(lambda name, mode: DwellAgent.from_config(mode), ("velocity",), "rule")
CONSTANT = AgentFactory(_constant, tuple(CONTROL_MODES), "baseline")
EXPLORE = AgentFactory(lambda name, mode: ExploreAgent.from_config(mode), category="baseline")
SAVED = AgentFactory(lambda name, mode: saved_policy(name.partition(":")[2], mode), _saved_modes,
                     _saved_category)  # fmt: skip
SHIPPED = AgentFactory(lambda name, mode: saved_policy(str(shipped_policy(name, mode)), mode),
                       lambda name: shipped_modes(name) or None, _shipped_category,
                       members=shipped_members)  # fmt: skip
TUNED = AgentFactory(tuned_factory, tuned_modes, tuned_category)
BEST_CLASSICAL = AgentFactory(pick_factory, tuple(CONTROL_MODES), "classical", resolve_pick)
UPPER_BOUND = AgentFactory(pick_factory, tuple(CONTROL_MODES), "oracle", resolve_pick)
MODE_CLASSICAL = AgentFactory(pick_factory, tuple(CONTROL_MODES), "classical", resolve_mode_pick)
