"""Which scenarios leave room for learning: measured once, on the test split, and kept.

A scenario has **headroom** when the best tuned classical controller or rule fails often in the
image loop while the same ladder with perfect sensing succeeds: ``best_classical``'s test
success is at most :data:`BEST_CLASSICAL_AT_MOST` and ``upper_bound``'s at least
:data:`UPPER_BOUND_AT_LEAST`. What fails the rule is retired as it is: never retuned until some
controller fails.

:func:`headroom_verdict` reads a benchmark's results (``--agents best_classical,upper_bound
--split test``); :func:`write_headroom` keeps the verdict in ``configs/benchmark/headroom.yaml``
with the run it came from, and ``--scenarios headroom`` then means ``default`` and the scenarios
with headroom (:func:`scenario_group`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from needle_gym.config import config_dir, read_yaml
from needle_gym.envs.scenarios import get_scenario, scenario_names
from needle_gym.io import atomic_write, plain

BEST_CLASSICAL_AT_MOST = 0.85
UPPER_BOUND_AT_LEAST = 0.95
AGENTS = ("best_classical", "upper_bound")
GROUPS = ("all", "headroom")


def headroom_path() -> Path:
    return config_dir() / "benchmark" / "headroom.yaml"


def headroom_verdict(results: Mapping[str, Any]) -> dict[str, Any]:
    """Each scenario's verdict from a benchmark's results.json object.

    Raises:
        ValueError: the run is not on the test split, or lacks one of :data:`AGENTS` somewhere.
    """
    if results.get("split") != "test":
        raise ValueError(f"headroom is measured on the test split; this run is on "
                         f"{results.get('split')!r}")  # fmt: skip
    out = {}
    for name, per_agent in results["scenarios"].items():
        missing = [a for a in AGENTS if a not in per_agent]
        if missing:
            raise ValueError(f"scenario {name!r}: the run has no {', '.join(missing)}")
        best, bound = per_agent["best_classical"], per_agent["upper_bound"]
        out[name] = {
            "best_classical": best.get("plays", "best_classical"),
            "best_classical_success": best["success_rate"],
            "best_classical_success_ci95": best["success_ci95"],
            "upper_bound": bound.get("plays", "upper_bound"),
            "upper_bound_success": bound["success_rate"],
            "upper_bound_success_ci95": bound["success_ci95"],
            "episodes": best["episodes"],
            "headroom": bool(best["success_rate"] <= BEST_CLASSICAL_AT_MOST
                             and bound["success_rate"] >= UPPER_BOUND_AT_LEAST),
        }  # fmt: skip
    return {"rule": {"best_classical_at_most": BEST_CLASSICAL_AT_MOST,
                     "upper_bound_at_least": UPPER_BOUND_AT_LEAST},
            "scenarios": out,
            "headroom": [n for n, v in out.items() if v["headroom"]],
            "retired": [n for n, v in out.items() if not v["headroom"] and n != "default"],
            "records_digest": results.get("records_digest"),
            "scenario_versions": results.get("scenario_versions", {})}  # fmt: skip


def merge_verdicts(verdicts: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One verdict from those of several test runs (a scenario that joined the suite later is
    measured in a run of its own), in the suite's order.

    Raises:
        ValueError: a scenario measured in more than one of them (it is measured once).
    """
    scenarios: dict[str, Any] = {}
    versions: dict[str, Any] = {}
    for v in verdicts:
        twice = sorted(set(scenarios) & set(v["scenarios"]))
        if twice:
            raise ValueError(f"scenario {twice[0]!r} is in two of the runs: headroom is "
                             "measured once per scenario")  # fmt: skip
        scenarios.update(v["scenarios"])
        versions.update(v.get("scenario_versions", {}))
    order = {n: i for i, n in enumerate(scenario_names())}
    scenarios = dict(sorted(scenarios.items(), key=lambda kv: order.get(kv[0], len(order))))
    return {"rule": verdicts[0]["rule"], "scenarios": scenarios,
            "headroom": [n for n, v in scenarios.items() if v["headroom"]],
            "retired": [n for n, v in scenarios.items() if not v["headroom"] and n != "default"],
            "records_digest": [str(v["records_digest"]) for v in verdicts],
            "scenario_versions": versions}  # fmt: skip


def write_headroom(verdict: Mapping[str, Any], stamp: Mapping[str, Any],
                   path: Path | None = None) -> Path:  # fmt: skip
    """Keep ``verdict`` (with who measured it) as the suite's headroom file."""
    header = (f"# Written by `{stamp['command']}` at {stamp['code_version']} from a test-split "
              "run of best_classical and\n# upper_bound (needle_gym/benchmark/headroom.py). "
              "Measured once: do not edit by hand.\n")  # fmt: skip
    body = yaml.safe_dump(plain({**verdict, "stamp": dict(stamp)}), sort_keys=False, width=100)
    return atomic_write(path or headroom_path(), header + body)


def load_headroom() -> dict[str, Any] | None:
    """The suite's headroom file, or None before it has been measured."""
    path = headroom_path()
    return read_yaml(path) if path.is_file() else None


def scenario_group(name: str) -> list[str]:
    """The scenarios of group ``name``: ``all`` (every shipped one) or ``headroom``
    (``default`` and those with headroom).

    Raises:
        ValueError: an unknown group, or ``headroom`` before it has been measured.
    """
    if name == "all":
        return list(scenario_names())
    if name == "headroom":
        verdict = load_headroom()
        if verdict is None:
            raise ValueError(f"--scenarios headroom: not measured yet ({headroom_path()} is "
                             "missing); measure it: needle-gym benchmark --scenarios all --agents "
                             "best_classical,upper_bound --split test, then needle-gym headroom "
                             "RUN_DIR --write")  # fmt: skip
        names = list(dict.fromkeys(["default", *verdict["headroom"]]))
        for n in names:
            measured = verdict.get("scenario_versions", {}).get(n)
            if measured is not None and measured != get_scenario(n).version:
                raise ValueError(f"scenario {n!r} is at version {get_scenario(n).version}, its "
                                 f"headroom was measured at version {measured}: a changed "
                                 "scenario is a new one, measured anew")  # fmt: skip
        return names
    raise ValueError(f"scenario group {name!r}: expected one of {', '.join(GROUPS)}")
