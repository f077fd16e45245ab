"""The project's agents as registry factories (:mod:`needle_gym.registry`).

The distribution registers each under its name in the entry-point group ``needle_gym.agents``
(pyproject.toml), so that ``make_agent("pd", "velocity")`` finds :data:`PD` here:

- ``pd``: the PD baseline (:mod:`.pd`); ``encoder_only``: the PD law on the encoder's idea of
  the tip, never the needle in the image (:mod:`.encoder_only`); ``dwell``: PD that waits where
  a breathing target dwells, velocity control (:mod:`.dwell`); ``constant:VALUE``: the same
  action every step (:mod:`.constant`);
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
from needle_gym_agents.pd import PDAgent
from needle_gym_agents.sb3 import load
from needle_gym_agents.shipped import shipped_modes, shipped_policy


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


PD = AgentFactory(lambda name, mode: PDAgent.from_config(mode))
ENCODER_ONLY = AgentFactory(lambda name, mode: EncoderOnlyAgent.from_config(mode))
DWELL = AgentFactory(lambda name, mode: DwellAgent.from_config(mode), ("velocity",))
CONSTANT = AgentFactory(_constant, tuple(CONTROL_MODES))
SAVED = AgentFactory(lambda name, mode: saved_policy(name.partition(":")[2], mode), _saved_modes)
SHIPPED = AgentFactory(lambda name, mode: saved_policy(str(shipped_policy(name, mode)), mode),
                       lambda name: shipped_modes(name) or None)  # fmt: skip
