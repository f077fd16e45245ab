"""The training queue: every learned agent of the benchmark, each over several training seeds,
run one after the other and journaled, so that a queue of hours resumes across sessions.

``configs/train/queue.yaml`` lists entries (a training config and the name it ships as), the
number of training seeds, and a wall-clock guard. Training seed ``i`` of an entry trains its
config with ``seed = i * seed_stride`` (far enough apart that no two seeds' envs share a reset
seed) for the config's ``total_timesteps``, in ``<root>/<ship>_seed<i>/``. The budget is steps,
so that what a seed learns does not depend on what else the machine ran meanwhile;
``max_wall_s`` only stops a run that hangs, and a seed it stopped says so (``stopped_by``),
then ships the run's best policy (its best evaluation in the image loop, on tune seeds) as
``models/<ship>_seed<i>.zip``, with ``config_file`` (the entry's config) and ``queue`` in its
metadata. ``<root>/journal.jsonl`` holds one line per shipped seed; a seed with a checkpoint
but no line resumes from the checkpoint.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from needle_gym.config import config_dir, read_yaml
from needle_gym.envs.task import REWARD_VERSION
from needle_gym.io import plain
from needle_gym_agents.mixture import make_training_env
from needle_gym_agents.sb3 import MAX_ENVS, load_train_config
from needle_gym_agents.shipped import IMITATED, SEED_FILE, ship
from needle_gym_agents.trainer import resume, train
from needle_gym_agents.training import BEST, latest_checkpoint


def default_queue_path() -> Path:
    return config_dir() / "train" / "queue.yaml"


@dataclass(frozen=True)
class QueueItem:
    """One training seed of one entry."""

    config: Path  # the training config that reproduces it
    ship: str  # <algo>_<control_mode>
    index: int  # the training seed's number (the shipped name's seed<index>)
    seed: int  # TrainConfig.seed
    max_wall_s: float

    @property
    def name(self) -> str:
        return f"{self.ship}_seed{self.index}"


def load_queue(path: str | os.PathLike[str] | None = None) -> list[QueueItem]:
    """The queue's items, entry by entry and seed by seed, every config loaded and checked.

    Raises:
        ValueError: a bad key, count or ship name, or a config that does not load.
    """
    path = Path(path or default_queue_path())
    q = read_yaml(path)
    unknown = set(q) - {"seeds", "seed_stride", "max_wall_s", "entries", "order"}
    if unknown:
        raise ValueError(f"{path}: unknown keys {sorted(unknown)}")
    seeds, stride, wall = q.get("seeds"), q.get("seed_stride", 1000), q.get("max_wall_s")
    if not (isinstance(seeds, int) and seeds >= 1 and isinstance(stride, int)
            and stride >= MAX_ENVS and isinstance(wall, int | float) and wall > 0):  # fmt: skip
        raise ValueError(f"{path}: expected seeds >= 1, seed_stride >= {MAX_ENVS} and "
                         f"max_wall_s > 0; got {seeds}, {stride}, {wall}")  # fmt: skip
    order = q.get("order", "entry")
    if order not in ("entry", "seed"):
        raise ValueError(f"{path}: order={order!r}: expected entry (each entry's seeds in turn) "
                         "or seed (seed 0 of every entry, then seed 1, ...)")  # fmt: skip
    items = []
    for entry in q.get("entries") or []:
        unknown = set(entry) - {"config", "ship", "seeds"}
        if unknown:
            raise ValueError(f"{path}: entry {entry.get('ship')!r}: unknown keys {sorted(unknown)}")
        count = entry.get("seeds", seeds)
        if not (isinstance(count, int) and count >= 1):
            raise ValueError(f"{path}: entry {entry.get('ship')!r}: seeds={count!r}: expected >= 1")
        config = Path(entry["config"])
        config = config if config.is_absolute() else path.parent / config
        parsed = SEED_FILE.fullmatch(str(entry["ship"]))
        if parsed is None or parsed["seed"] is not None:
            raise ValueError(f"{path}: ship {entry['ship']!r}: expected <algo>_<control_mode>")
        cfg = load_train_config(config)
        mode = _control_mode_of(cfg)
        # an imitated policy ships as dagger: a PPO network whose config imitates a controller
        kind = IMITATED if cfg.algo == "ppo" and cfg.imitate is not None else cfg.algo
        if (kind, mode) != (parsed["kind"], parsed["mode"]):
            raise ValueError(f"{path}: {config.name} trains {kind} in {mode} control, not "
                             f"{entry['ship']}")  # fmt: skip
        items += [QueueItem(config, entry["ship"], i, i * stride, float(wall))
                  for i in range(count)]  # fmt: skip
    if not items:
        raise ValueError(f"{path}: no entries")
    if order == "seed":  # a queue stopped early then holds a few seeds of every entry
        items.sort(key=lambda item: item.index)  # stable: the entries' order within a seed
    return items


def _control_mode_of(cfg: Any) -> str:
    """The control mode a training config's env runs in (its scenarios' when it names them)."""
    env = make_training_env(**cfg.env)
    try:
        return str(env.unwrapped.base_config.env.control_mode)
    finally:
        env.close()


def config_name(path: Path) -> str:
    """``path`` relative to the configs folder when it is a shipped config (portable), else as
    given."""
    try:
        return str(path.resolve().relative_to(config_dir().resolve()))
    except ValueError:
        return str(path)


def item_key(item: QueueItem) -> str:
    """What a journal line answers for: the item, the training config as it loads (what trains
    the seed: a comment or the file's layout changes nothing, any value does) and the env's
    reward (a seed trained on another reward is trained again)."""
    loaded = json.dumps(plain(load_train_config(item.config).to_dict()), sort_keys=True)
    digest = hashlib.sha256(loaded.encode()).hexdigest()[:16]
    return f"{item.name}/{item.seed}/{item.max_wall_s:g}/{digest}/r{REWARD_VERSION}"


def read_journal(path: Path) -> dict[str, dict[str, Any]]:
    done = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                entry = json.loads(line)
                done[entry["key"]] = entry
            except (ValueError, KeyError):
                continue  # a line cut short by a kill
    return done


def claim_run_dir(root: Path, name: str, key: str) -> Path:
    """The run directory of ``name``, for ``key``: a run left there for another key (its config
    or the env's reward changed since) is moved to ``root/discarded/`` rather than resumed."""
    run_dir, stamp = root / name, root / name / "queue_key"
    if run_dir.is_dir() and not (stamp.is_file() and stamp.read_text().strip() == key):
        aside = root / "discarded" / f"{name}-{time.strftime('%Y%m%dT%H%M%S')}"
        aside.parent.mkdir(parents=True, exist_ok=True)
        run_dir.rename(aside)
    run_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(key + "\n")
    return run_dir


def run_queue(items: Sequence[QueueItem], root: str | os.PathLike[str],
              models: str | os.PathLike[str] | None = None,
              log: Any = print) -> list[dict[str, Any]]:  # fmt: skip
    """Train and ship every item the journal of ``root`` does not hold, one at a time.

    Returns:
        The journal entries of ``items`` (the ones made now and the ones found).
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    journal = root / "journal.jsonl"
    done = read_journal(journal)
    out = []
    for n, item in enumerate(items, 1):
        key = item_key(item)
        if key in done:
            out.append(done[key])
            continue
        run_dir = claim_run_dir(root, item.name, key)
        start = time.monotonic()
        cfg = load_train_config(item.config, seed=item.seed, max_wall_s=item.max_wall_s)
        log(f"[{n}/{len(items)}] {item.name}: {item.config.name}, seed {item.seed}, "
            f"{cfg.total_timesteps} steps (guard {item.max_wall_s:.0f} s)")  # fmt: skip
        last = latest_checkpoint(run_dir, cfg.algo) if run_dir.is_dir() else None
        final = resume(run_dir) if last is not None and last.steps < cfg.total_timesteps \
            else train(cfg, run_dir)  # fmt: skip
        best = run_dir / f"{BEST}.zip"
        chosen = best if best.is_file() and best.with_suffix(".json").is_file() else final
        meta = json.loads(final.with_suffix(".json").read_text())
        stopped_by = "steps" if meta["steps"] >= cfg.total_timesteps else "wall_clock"
        extra = {"config_file": config_name(item.config), "training_seed": item.index,
                 "queue": {"seed": item.seed, "max_wall_s": item.max_wall_s,
                           "stopped_by": stopped_by}}  # fmt: skip
        shipped = ship(chosen, item.name, models, extra=extra)
        entry = {"key": key, "name": item.name, "shipped": str(shipped),
                 "steps": meta["steps"], "wall_time_s": meta["wall_time_s"],
                 "stopped_by": stopped_by, "queue_wall_s": time.monotonic() - start}  # fmt: skip
        with journal.open("a") as fh:
            fh.write(json.dumps(plain(entry)) + "\n")
        log(f"  shipped {shipped} ({meta['steps']} steps, {meta['wall_time_s']:.0f} s"
            + (", STOPPED BY THE WALL-CLOCK GUARD: not the config's budget)"
               if stopped_by == "wall_clock" else ")"))  # fmt: skip
        out.append(entry)
    return out
