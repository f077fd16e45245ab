"""The one search that tunes every classical controller and rule: the same budget, the same seeds.

For each target (a scenario, or a control mode's training mixture) and each controller of
:data:`~needle_gym_agents.tuned.CONTROLLERS` that acts in the target's mode, one unit of work
(``configs/tuning/classical.yaml`` holds the budget and the ranges):

1. a seeded Optuna TPE search (``search.trials`` candidates), each candidate scored on
   ``search.episodes_per_scenario`` surrogate episodes per scenario of the target;
2. the best ``rescore.top`` candidates scored again in the image loop, on ``rescore.episodes``
   episodes in all; the best of them by that score is the tuned controller;
3. that controller scored with oracle sensing on ``oracle.episodes`` episodes: how well it does
   when perception is perfect (the upper bound's pick).

Every episode is on the ``tune`` split (never ``test``): the search on block ``search.block``,
the image loop and the oracle on ``rescore.block``. The score is the benchmark's normalised
score (0.5 success + 0.5 accuracy), averaged over the episodes. A unit is deterministic in the
config (the sampler's seed and the episodes' seeds), so a rerun finds the same gains.

:func:`run_tuning` runs the units on worker processes, one line per finished unit in a journal
(a stopped run resumes), and :func:`write_tuned` writes ``configs/agents/tuned/<target>.yaml``.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from needle_gym.benchmark.runner import evaluate
from needle_gym.benchmark.summary import normalised_score
from needle_gym.config import config_dir, read_yaml
from needle_gym.envs.scenarios import get_scenario, scenario_names
from needle_gym.io import atomic_write, plain
from needle_gym.progress import ProgressReporter
from needle_gym.workers import worker_pool
from needle_gym_agents.tuned import CONTROLLERS, build_controller, tuned_dir

SENSING = {name: {"env": {"sensing": name}} for name in ("surrogate", "image", "oracle")}
SPLIT = "tune"  # the only split tuning runs on


def default_config_path() -> Path:
    return config_dir() / "tuning" / "classical.yaml"


@dataclass(frozen=True)
class Target:
    """What one tuned file is for: a scenario, or a training mixture of one control mode."""

    name: str
    control_mode: str
    scenarios: tuple[str, ...]


def load_tuning_config(path: str | Path | None = None) -> dict[str, Any]:
    """The tuning config, checked: every controller known, every range sound.

    Raises:
        ValueError: what is wrong, and where.
    """
    path = Path(path or default_config_path())
    cfg = read_yaml(path)
    for section, keys in (("search", ("trials", "episodes_per_scenario", "block", "sampler_seed")),
                          ("rescore", ("top", "episodes", "block")),
                          ("oracle", ("episodes", "block"))):  # fmt: skip
        for key in keys:
            value = cfg.get(section, {}).get(key)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{path}: {section}.{key}={value!r}: expected an integer >= 0")
        if section != "search" and cfg[section].get("episodes", 1) < 1:
            raise ValueError(f"{path}: {section}.episodes must be at least 1")
    if cfg["search"]["trials"] < 1 or cfg["rescore"]["top"] < 1:
        raise ValueError(f"{path}: search.trials and rescore.top must be at least 1")
    for name, c in cfg.get("controllers", {}).items():
        if name not in CONTROLLERS:
            raise ValueError(f"{path}: controller {name!r}: expected one of "
                             f"{', '.join(CONTROLLERS)}")  # fmt: skip
        for mode, space in c["space"].items():
            if mode not in CONTROLLERS[name].modes:
                raise ValueError(f"{path}: {name} does not act in {mode} control")
            for param, r in space.items():
                low, high = r.get("low"), r.get("high")
                if not (isinstance(low, int | float) and isinstance(high, int | float)
                        and low < high and (low > 0 or not r.get("log"))):  # fmt: skip
                    raise ValueError(f"{path}: {name}.{mode}.{param}: expected low < high "
                                     f"(low > 0 with log), got {r}")  # fmt: skip
    return cfg


def targets_of(cfg: Mapping[str, Any], names: Sequence[str] | None = None) -> list[Target]:
    """The targets the config tunes (or those of ``names``, which may name scenario files: the
    candidates screened before they join the suite), in the benchmark's order.

    Raises:
        ValueError: a name that is neither a scenario the config tunes nor one of its mixtures.
    """
    t = cfg["targets"]
    scenarios = scenario_names() if t.get("scenarios") == "all" else list(t.get("scenarios", []))
    out = {s: Target(s, get_scenario(s).control_mode, (s,)) for s in scenarios}
    for name, members in t.get("mixtures", {}).items():
        modes = {get_scenario(s).control_mode for s in members}
        if len(modes) != 1:
            raise ValueError(f"mixture {name!r} mixes control modes {sorted(modes)}")
        out[name] = Target(name, modes.pop(), tuple(members))
    if names is None:
        return list(out.values())
    for path in (n for n in names if n.endswith((".yaml", ".yml"))):
        # a scenario candidate, tuned before it joins the suite: its file is named by the
        # scenario's own name, which must not shadow a shipped target
        scenario = get_scenario(path)
        if scenario.name in out or scenario.name in scenario_names():
            raise ValueError(f"{path}: its name {scenario.name!r} is a shipped target's")
        out[path] = Target(scenario.name, scenario.control_mode, (path,))
    unknown = [n for n in names if n not in out]
    if unknown:
        raise ValueError(f"targets {unknown}: expected some of {', '.join(out)} "
                         "or a scenario file (.yaml)")  # fmt: skip
    return [out[n] for n in names]


def units_of(cfg: Mapping[str, Any], targets: Sequence[Target]) -> list[tuple[Target, str]]:
    """(target, controller) for every controller of the config that acts in the target's mode."""
    return [(t, c) for t in targets for c, spec in cfg["controllers"].items()
            if t.control_mode in spec["space"]]  # fmt: skip


def score(controller: str, target: Target, gains: Mapping[str, float], episodes: int,
          block: int, sensing: str) -> dict[str, float]:  # fmt: skip
    """The mean normalised score and the success rate of ``controller`` with ``gains`` on
    ``episodes`` tune episodes, spread evenly over the target's scenarios."""
    per = max(1, round(episodes / len(target.scenarios)))
    agent = build_controller(controller, target.control_mode, gains)
    records = [r for s in target.scenarios
               for r in evaluate(agent, s, per, seed=block, backend="serial", progress=False,
                                 env_overrides=SENSING[sensing], split=SPLIT)]  # fmt: skip
    errors = [r.error for r in records if r.error]
    if errors:
        raise RuntimeError(f"{controller} on {target.name}: {len(errors)} episodes raised, "
                           f"the first: {errors[0]}")  # fmt: skip
    return {"score": float(np.mean([normalised_score(r) for r in records])),
            "success_rate": float(np.mean([r.success for r in records])),
            "episodes": len(records)}  # fmt: skip


def tune_unit(cfg: Mapping[str, Any], target: Target, controller: str) -> dict[str, Any]:
    """Search, re-score and oracle-score one controller on one target (see the module)."""
    import optuna  # the `tune` extra

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = time.perf_counter()
    space = cfg["controllers"][controller]["space"][target.control_mode]
    s, r, o = cfg["search"], cfg["rescore"], cfg["oracle"]
    episodes = s["episodes_per_scenario"] * len(target.scenarios)

    def objective(trial: Any) -> float:
        gains = {k: trial.suggest_float(k, v["low"], v["high"], log=bool(v.get("log")))
                 for k, v in space.items()}  # fmt: skip
        return score(controller, target, gains, episodes, s["block"], "surrogate")["score"]

    study = optuna.create_study(direction="maximize",
                                sampler=optuna.samplers.TPESampler(seed=s["sampler_seed"]))
    study.optimize(objective, n_trials=s["trials"])
    ranked = sorted(study.trials, key=lambda t: (-t.value, t.number))
    candidates: list[dict[str, Any]] = []
    for t in ranked:
        if len(candidates) == r["top"]:
            break
        if all(c["gains"] != t.params for c in candidates):
            candidates.append({"gains": dict(t.params), "surrogate_score": float(t.value),
                               "trial": t.number})  # fmt: skip
    for c in candidates:
        c["image"] = score(controller, target, c["gains"], r["episodes"], r["block"], "image")
    best = max(candidates, key=lambda c: c["image"]["score"])  # the first of equals: search order
    oracle = score(controller, target, best["gains"], o["episodes"], o["block"], "oracle")
    return {"target": target.name, "controller": controller,
            "category": CONTROLLERS[controller].category,
            "gains": best["gains"], "tune_score": best["image"]["score"],
            "tune_success_rate": best["image"]["success_rate"],
            "surrogate_score": best["surrogate_score"],
            "oracle_score": oracle["score"], "oracle_success_rate": oracle["success_rate"],
            "candidates": candidates, "wall_s": time.perf_counter() - start}  # fmt: skip


def _cost(target: Target) -> int:
    """A unit's relative wall time: a moving tissue's frames cost several static ones."""
    return sum(4 if "tissue_motion" in get_scenario(s).overrides else 1 for s in target.scenarios)


def config_hash(cfg: Mapping[str, Any]) -> str:
    return hashlib.sha256(json.dumps(plain(cfg), sort_keys=True).encode()).hexdigest()


def budget_hash(cfg: Mapping[str, Any]) -> str:
    """The hash of what makes two runs' tunings comparable: the config without its targets
    (the budget, the seeds and the ranges), so that tuning another target keeps the rest."""
    return config_hash({k: v for k, v in cfg.items() if k != "targets"})


def _unit_key(target: Target, controller: str, cfg_hash: str) -> str:
    return f"{target.name}/{controller}/{cfg_hash[:16]}"


def run_tuning(cfg: Mapping[str, Any], targets: Sequence[Target], run_dir: Path,
               workers: int = 1, progress: bool = True) -> dict[str, dict[str, Any]]:  # fmt: skip
    """Every unit of ``targets``, on ``workers`` processes (1: here), journaled in
    ``run_dir/journal.jsonl``: units it holds (for this very config) are not run again.

    Returns:
        ``{target: {controller: unit result}}``.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    journal = run_dir / "journal.jsonl"
    cfg_hash = config_hash(cfg)
    done: dict[str, dict[str, Any]] = {}
    if journal.exists():
        for line in journal.read_text().splitlines():
            try:
                entry = json.loads(line)
                done[entry["key"]] = entry["result"]
            except (ValueError, KeyError):
                continue  # a line cut short by a kill
    units = units_of(cfg, targets)
    # the mixtures first (the per-mode rivals), then the long units, so that no worker is left
    # alone with one at the end
    todo = sorted((u for u in units if _unit_key(*u, cfg_hash) not in done),
                  key=lambda u: (len(u[0].scenarios) == 1, -_cost(u[0])))  # fmt: skip
    bar = ProgressReporter(len(units), initial=len(units) - len(todo), desc="tuning",
                           unit="units", disable=not progress, every_pct=1.0)  # fmt: skip

    def record(unit: tuple[Target, str], result: dict[str, Any]) -> None:
        done[_unit_key(*unit, cfg_hash)] = result
        with journal.open("a") as fh:
            fh.write(json.dumps({"key": _unit_key(*unit, cfg_hash), "result": result}) + "\n")
        bar.advance()

    try:
        if workers <= 1:
            for unit in todo:
                record(unit, tune_unit(cfg, *unit))
        else:
            with worker_pool(workers) as pool:
                futures = {pool.submit(tune_unit, cfg, *u): u for u in todo}
                for f in as_completed(futures):
                    record(futures[f], f.result())
    finally:
        bar.close()
    out: dict[str, dict[str, Any]] = {}
    for t, c in units:
        out.setdefault(t.name, {})[c] = done[_unit_key(t, c, cfg_hash)]
    return out


def summarize(cfg: Mapping[str, Any], targets: Sequence[Target],
              results: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:  # fmt: skip
    """The tuning command's JSON: the budget, and per target each controller's tuned gains and
    tune scores, and the two picks."""
    per_target = {}
    for t in targets:
        units = results[t.name]
        # ties go to the simpler controller: the config's order (pd, pid, dwell)
        best = max(units, key=lambda c: (units[c]["tune_score"], -list(units).index(c)))
        bound = max(units, key=lambda c: (units[c]["oracle_score"], -list(units).index(c)))
        per_target[t.name] = {
            "control_mode": t.control_mode, "scenarios": list(t.scenarios),
            "best_classical": best, "upper_bound": bound,
            "controllers": {c: {k: u[k] for k in ("category", "gains", "tune_score",
                                                  "tune_success_rate", "surrogate_score",
                                                  "oracle_score", "oracle_success_rate")}
                            for c, u in units.items()},
        }  # fmt: skip
    s, r = cfg["search"], cfg["rescore"]
    return {"split": SPLIT,
            "budget": {"trials": s["trials"], "episodes_per_scenario": s["episodes_per_scenario"],
                       "search_block": s["block"], "sampler_seed": s["sampler_seed"],
                       "rescore_top": r["top"], "rescore_episodes": r["episodes"],
                       "rescore_block": r["block"], "oracle_episodes": cfg["oracle"]["episodes"],
                       "sampler": "optuna TPESampler"},
            "config_sha256": config_hash(cfg), "budget_sha256": budget_hash(cfg),
            "targets": per_target}  # fmt: skip


def write_tuned(summary: Mapping[str, Any], stamp: Mapping[str, Any],
                out: Path | None = None) -> list[Path]:  # fmt: skip
    """``<out>/<target>.yaml`` for every target of ``summary`` (default: the shipped folder)."""
    out = Path(out or tuned_dir())
    paths = []
    for name, t in summary["targets"].items():
        body = {"target": name, **t, "budget": summary["budget"],
                "config_sha256": summary["config_sha256"], "run_dir": summary.get("run_dir"),
                "stamp": dict(stamp)}  # fmt: skip
        header = (f"# Written by `{stamp['command']}` at {stamp['code_version']}: the\n"
                  "# classical ladder's gains tuned on the tune split (agents/gain_search.py).\n"
                  "# Do not edit by hand: rerun the command.\n")  # fmt: skip
        text = header + yaml.safe_dump(plain(body), sort_keys=False, width=100)
        paths.append(atomic_write(out / f"{name}.yaml", text))
    return paths


def is_finite_summary(summary: Mapping[str, Any]) -> bool:
    """Whether every score in ``summary`` is a finite number (what a written file must hold)."""
    return all(math.isfinite(v) for t in summary["targets"].values()
               for c in t["controllers"].values()
               for k, v in c.items() if k.endswith(("score", "rate")))  # fmt: skip
