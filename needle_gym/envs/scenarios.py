"""Named, versioned benchmark scenarios: env overrides and reset distributions.

A scenario is a YAML file (the shipped ones are in ``configs/scenarios/``)::

    name: moving_target
    version: 1
    episodes: 100             # the benchmark's default episode count
    summary: what makes it hard (the physical mechanism), one sentence
    base: [default]           # optional: scenarios merged first, in order
    overrides:                # config sections, as gym.make's keyword overrides
      env: {randomize_medium: true}
      tissue_motion: {amplitude_mm: [1.0, 3.0]}

Use one by name or by path: ``gym.make("NeedleInsert-v0", scenario="moving_target")`` or
``scenario="my_scenarios/deep.yaml"``; keyword overrides given to ``gym.make`` go on top. Your
own files can ``base:`` on the shipped ones. :func:`scenario_names` lists the shipped ones.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from needle_gym.config import config_dir, load_config, merge, read_yaml

SCENARIO_KEYS = ("name", "version", "episodes", "summary", "base", "overrides")


@dataclass(frozen=True)
class Scenario:
    """One benchmark scenario.

    Attributes:
        name: Its name (the file's stem for the shipped ones).
        version: Bumped whenever its overrides change, so that results name what they ran.
        summary: The physical mechanism that makes it hard, in one sentence.
        overrides: Config sections merged over the defaults and the medium preset.
        episodes: The benchmark's default number of episodes.
    """

    name: str
    version: int
    summary: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    episodes: int = 100

    @property
    def control_mode(self) -> str:
        """The control mode the scenario's agent must use."""
        return str(self.overrides.get("env", {}).get("control_mode", "velocity"))

    @property
    def label(self) -> str:
        """``name@vN``: what a result ran."""
        return f"{self.name}@v{self.version}"


def scenario_dir() -> Path:
    """The folder of the shipped scenarios."""
    return config_dir() / "scenarios"


@functools.cache
def scenario_names() -> tuple[str, ...]:
    """The shipped scenarios, in the benchmark's order (``order`` in their folder's index)."""
    index = read_yaml(scenario_dir() / "index.yaml")
    names = tuple(index.get("order", []))
    found = {p.stem for p in scenario_dir().glob("*.yaml")} - {"index"}
    if set(names) != found:
        raise ValueError(f"{scenario_dir()}/index.yaml lists {sorted(names)}, the folder holds "
                         f"{sorted(found)}")  # fmt: skip
    return names


def get_scenario(name_or_path: str | Scenario) -> Scenario:
    """A shipped scenario by name, or one from a YAML file (a path ending in .yaml/.yml).

    Raises:
        ValueError: an unknown name, a bad file (unknown key, wrong type, a cycle of bases) or
            overrides that the config rejects (the message names the key).
        FileNotFoundError: a path that does not exist.
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    return _load(str(name_or_path), ())


def _path_of(name_or_path: str) -> Path:
    if name_or_path.endswith((".yaml", ".yml")):
        return Path(name_or_path)
    if name_or_path not in scenario_names():
        raise ValueError(f"scenario={name_or_path!r}: expected one of "
                         f"{', '.join(scenario_names())} or a path to a .yaml file")  # fmt: skip
    return scenario_dir() / f"{name_or_path}.yaml"


def _load(name_or_path: str, chain: tuple[str, ...]) -> Scenario:
    if name_or_path in chain:
        raise ValueError(f"scenario bases form a cycle: {' -> '.join((*chain, name_or_path))}")
    path = _path_of(name_or_path)
    data = read_yaml(path)
    unknown = sorted(set(data) - set(SCENARIO_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown key {unknown[0]!r}; allowed: {', '.join(SCENARIO_KEYS)}")
    bases = data.get("base", [])
    bases = [bases] if isinstance(bases, str) else list(bases)
    overrides: dict[str, Any] = {}
    for base in bases:
        overrides = merge(overrides, _load(str(base), (*chain, name_or_path)).overrides)
    own = data.get("overrides", {}) or {}
    if not isinstance(own, Mapping):
        raise ValueError(f"{path}: overrides must be a mapping of config sections")
    scenario = Scenario(
        name=str(data.get("name", path.stem)),
        version=_positive_int(data.get("version", 1), "version", path),
        summary=str(data.get("summary", "")),
        overrides=merge(overrides, own),
        episodes=_positive_int(data.get("episodes", 100), "episodes", path),
    )
    _validate(scenario, path)
    return scenario


def _positive_int(value: Any, key: str, path: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{path}: {key}={value!r}: expected a positive integer")
    return value


def _validate(scenario: Scenario, path: Path) -> None:
    """Build the config once so that a bad override fails here, naming the file."""
    try:
        load_config(**scenario.overrides)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
