"""The policies shipped in ``models/``, by name: ``ppo``, ``sac`` (one per control mode) and
``dagger`` (velocity: a PPO network that imitated the dwell rule,
:mod:`needle_gym_agents.imitation`, shipped where RL on the surrogate did not improve it in the
image loop).

Each shipped policy is ``models/<algo>_<control_mode>.zip`` with its ``.json`` metadata (the
algorithm, scenario and sensing it was trained on, steps, wall time, seed, commit and its
evaluation) and, when trained with ``VecNormalize``, its statistics. The benchmark's
``--agents pd,ppo,sac`` picks, for each scenario, the policy of the scenario's control mode;
``ppo_force`` names one explicitly.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import needle_gym
from needle_gym.config import CONTROL_MODES
from needle_gym.io import write_json
from needle_gym_agents.sb3 import ALGORITHMS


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


# what a shipped name's first part may be: an SB3 algorithm, or how the policy was made
IMITATED = "dagger"  # a PPO network trained by imitation (its metadata has ``imitation``)
KINDS = (*ALGORITHMS, IMITATED)
# a shipped file's stem: <kind>_<mode>, or <kind>_<mode>_seed<K> for one of several training seeds
SEED_FILE = re.compile(rf"(?P<kind>{'|'.join(KINDS)})_(?P<mode>{'|'.join(CONTROL_MODES)})"
                       r"(?:_seed(?P<seed>\d+))?")  # fmt: skip


def split_name(name: str) -> tuple[str, str]:
    """``(kind, mode)`` of a shipped name without its member (``ppo_velocity`` -> ``("ppo",
    "velocity")``, ``recurrent_ppo`` -> ``("recurrent_ppo", "")``); a kind may hold ``_``."""
    for kind in sorted(KINDS, key=len, reverse=True):
        if name == kind or name.startswith(f"{kind}_"):
            return kind, name[len(kind) + 1:]
    return name.partition("_")[::2]


def is_shipped_name(name: str) -> bool:
    """Whether ``name`` asks for a shipped policy (``ppo`` or ``ppo_velocity``, ...)."""
    kind, mode = split_name(name)
    return kind in KINDS and (not mode or mode in CONTROL_MODES)


def shipped_modes(name: str) -> tuple[str, ...]:
    """The control modes in which the shipped policy ``name`` exists (those with a zip, or with
    zips of its training seeds)."""
    base, _, member = name.partition(":")
    kind, mode = split_name(base)
    modes = (mode,) if mode else CONTROL_MODES
    if member:
        return tuple(m for m in modes if (models_dir() / f"{kind}_{m}_{member}.zip").is_file())
    return tuple(m for m in modes
                 if (models_dir() / f"{kind}_{m}.zip").is_file() or shipped_seeds(kind, m))


def shipped_seeds(kind: str, control_mode: str) -> list[int]:
    """The training seeds shipped for ``kind`` in ``control_mode``
    (``models/<kind>_<mode>_seed<K>.zip``), sorted."""
    found = (SEED_FILE.fullmatch(p.stem) for p in models_dir().glob(f"{kind}_{control_mode}_*.zip"))
    return sorted(int(m["seed"]) for m in found if m and m["kind"] == kind)


def shipped_members(name: str, control_mode: str) -> list[str] | None:
    """``name``'s training seeds in ``control_mode`` as agent names (``ppo:seed0``, ...): what
    a benchmark runs for ``ppo``; None when ``name`` is one policy already."""
    if ":" in name:
        return None
    seeds = shipped_seeds(split_name(name)[0], control_mode)
    return [f"{name}:seed{k}" for k in seeds] or None


def shipped_policy(name: str, control_mode: str) -> Path:
    """The zip of the shipped policy ``name`` for a scenario in ``control_mode``.

    Raises:
        ValueError: the name is no shipped policy, or asks for another control mode.
    """
    base, _, member = name.partition(":")
    algo, mode = split_name(base)
    if mode and mode != control_mode:
        raise ValueError(f"agent {name!r} acts in {mode} control; this scenario is in "
                         f"{control_mode} control (use {algo!r} to pick by scenario)")  # fmt: skip
    stem = f"{algo}_{control_mode}" + (f"_{member}" if member else "")
    path = models_dir() / f"{stem}.zip"
    seeds = shipped_seeds(algo, control_mode)
    if not path.is_file() and not member and seeds:
        raise ValueError(f"agent {name!r} has {len(seeds)} training seeds in {control_mode} "
                         f"control: name one ({algo}:seed{seeds[0]}); a benchmark of {name!r} "
                         "runs them all")  # fmt: skip
    if not path.is_file():
        known = ", ".join(shipped_names()) or "none"
        raise ValueError(f"agent {name!r}: no shipped policy {stem} in {models_dir()} "
                         f"(shipped: {known}; train one with needle-gym train)")  # fmt: skip
    return path


def ship(policy: str | os.PathLike[str], name: str, folder: str | os.PathLike[str] | None = None,
         extra: dict | None = None) -> Path:  # fmt: skip
    """Copy a saved policy (zip, metadata, VecNormalize statistics) into the models folder as
    ``name`` (``ppo_velocity``, ...), recording where it came from; returns the new zip.

    The run's best model is what ``needle-gym train --ship NAME`` ships: the policy of its best
    evaluation in the image loop, on training-range seeds (the benchmark's stay unseen); its
    metadata then also records the whole run's steps and wall time (``run``).

    Raises:
        ValueError: a name that is no ``<algo>_<control_mode>``, or a policy of another
            algorithm or control mode than the name says.
        FileNotFoundError: no policy or metadata at ``policy``.
    """
    src = Path(policy)
    parsed = SEED_FILE.fullmatch(name)
    if parsed is None:
        raise ValueError(f"ship name {name!r}: expected <algo>_<control_mode>, e.g. ppo_velocity, "
                         "or <algo>_<control_mode>_seed<K> for one of several training seeds")
    algo, mode = parsed["kind"], parsed["mode"]
    meta_path = src.with_suffix(".json")
    if not (src.is_file() and meta_path.is_file()):
        raise FileNotFoundError(f"no saved policy with metadata at {src}")
    meta = json.loads(meta_path.read_text())
    imitated = meta["algo"] == "ppo" and bool(meta.get("imitation"))
    made = IMITATED if algo == IMITATED and imitated else meta["algo"]  # dagger: imitated PPO
    if (made, meta["env"].get("control_mode", "velocity")) != (algo, mode):
        what = f"{meta['algo']}{' (imitated)' if imitated else ''}"
        raise ValueError(f"{src} is {what} in {meta['env'].get('control_mode')} "
                         f"control, not {name}")  # fmt: skip
    out = Path(folder) if folder is not None else models_dir()
    out.mkdir(parents=True, exist_ok=True)
    if meta.get("vecnormalize"):
        shutil.copyfile(src.parent / meta["vecnormalize"], out / f"{name}_vecnormalize.pkl")
        meta["vecnormalize"] = f"{name}_vecnormalize.pkl"
    final = src.parent / f"{meta['algo']}.json"  # the run's last policy: the whole run's time
    if final.is_file() and final != meta_path:
        last = json.loads(final.read_text())
        meta["run"] = {"steps": last["steps"], "wall_time_s": last["wall_time_s"]}
    shutil.copyfile(src, out / f"{name}.zip")
    write_json(out / f"{name}.json", {**meta, "shipped_from": str(src), **(extra or {})})
    return out / f"{name}.zip"
