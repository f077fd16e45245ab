"""The policies shipped in ``models/``, by name: ``ppo``, ``sac`` (one per control mode).

Each shipped policy is ``models/<algo>_<control_mode>.zip`` with its ``.json`` metadata (the
algorithm, scenario and sensing it was trained on, steps, wall time, seed, commit and its
evaluation) and, when trained with ``VecNormalize``, its statistics. The benchmark's
``--agents pd,ppo,sac`` picks, for each scenario, the policy of the scenario's control mode;
``ppo_force`` names one explicitly.
"""

from __future__ import annotations

import os
from pathlib import Path

import needle_gym
from agents.sb3 import ALGORITHMS
from needle_gym.config import CONTROL_MODES


def models_dir() -> Path:
    """The folder of shipped policies.

    ``$NEEDLE_GYM_MODELS_DIR`` if set; else the copy inside an installed wheel
    (``needle_gym/models``); else the source checkout's top-level ``models/``.
    """
    env = os.environ.get("NEEDLE_GYM_MODELS_DIR")
    package = Path(needle_gym.__file__).resolve().parent
    installed = package / "models"
    return Path(env) if env else installed if installed.is_dir() else package.parent / "models"


def shipped_names() -> list[str]:
    """The shipped policies' file stems (``ppo_velocity``, ...), sorted."""
    folder = models_dir()
    return sorted(p.stem for p in folder.glob("*.zip")) if folder.is_dir() else []


def is_shipped_name(name: str) -> bool:
    """Whether ``name`` asks for a shipped policy (``ppo`` or ``ppo_velocity``, ...)."""
    algo, _, mode = name.partition("_")
    return algo in ALGORITHMS and (not mode or mode in CONTROL_MODES)


def shipped_policy(name: str, control_mode: str) -> Path:
    """The zip of the shipped policy ``name`` for a scenario in ``control_mode``.

    Raises:
        ValueError: the name is no shipped policy, or asks for another control mode.
    """
    algo, _, mode = name.partition("_")
    if mode and mode != control_mode:
        raise ValueError(f"agent {name!r} acts in {mode} control; this scenario is in "
                         f"{control_mode} control (use {algo!r} to pick by scenario)")  # fmt: skip
    stem = f"{algo}_{control_mode}"
    path = models_dir() / f"{stem}.zip"
    if not path.is_file():
        known = ", ".join(shipped_names()) or "none"
        raise ValueError(f"agent {name!r}: no shipped policy {stem} in {models_dir()} "
                         f"(shipped: {known}; train one with needle-gym train)")  # fmt: skip
    return path
