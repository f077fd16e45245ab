"""The run folder of a training: saved policies with metadata, checkpoints, evaluation history.

    runs/<timestamp>/
      config.yaml                   the training config as resolved
      <algo>.zip, <algo>.json       the final policy and its metadata (what load() reads)
      best_model.zip, .json         the best evaluation's policy (success rate, then return)
      evaluations.csv, .json        one row per evaluation; training_curve.png
      checkpoints/<algo>_<steps>_steps.zip (+ _replay_buffer.pkl, _vecnormalize.pkl, .json)
      logs/                         SB3's progress.csv, and TensorBoard events when installed

Every file is written to a temporary name first and renamed; a checkpoint's ``.json`` is
written last, so a checkpoint listed by :func:`latest_checkpoint` is complete.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import needle_gym
from needle_gym.io import write_csv, write_json

CHECKPOINT_DIR = "checkpoints"
EVALUATIONS = "evaluations"  # .csv and .json
BEST = "best_model"
ROOT = Path(__file__).resolve().parent.parent


def atomic_save(save: Callable[[str], Any], path: Path) -> Path:
    """Call ``save(tmp)`` with a temporary name beside ``path``, then rename it to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        save(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def git_state(root: Path = ROOT) -> dict[str, Any]:
    """The checkout's commit and whether tracked files differ from it (None outside git)."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                                 timeout=10, check=True)  # fmt: skip
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip()

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def versions() -> dict[str, str | None]:
    """Versions of the packages a policy depends on."""
    out: dict[str, str | None] = {}
    for name in ("needle_gym", "stable_baselines3", "torch", "gymnasium", "numpy"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    if out["needle_gym"] is None:  # a source checkout that is not installed

        out["needle_gym"] = needle_gym.__version__
    return out


def save_policy(model: Any, path: Path, meta: dict[str, Any], vec_normalize: Any = None) -> Path:
    """Save ``model`` as ``path`` (.zip), ``meta`` beside it (.json) and the obs statistics."""
    if vec_normalize is not None:
        norm = path.with_name(f"{path.stem}_vecnormalize.pkl")
        atomic_save(vec_normalize.save, norm)
        meta = {**meta, "vecnormalize": norm.name}
    atomic_save(model.save, path)
    write_json(path.with_suffix(".json"), meta)
    return path


@dataclass(frozen=True)
class Checkpoint:
    """One complete checkpoint: the model, and what else it saved."""

    steps: int
    model: Path
    replay_buffer: Path | None
    vec_normalize: Path | None
    wall_time_s: float
    eval_time_s: float = 0.0


def _stem(run_dir: Path, algo: str, steps: int) -> Path:
    return Path(run_dir) / CHECKPOINT_DIR / f"{algo}_{steps:010d}_steps"


def save_checkpoint(model: Any, run_dir: Path, algo: str, wall_time_s: float,
                    vec_normalize: Any = None, keep: int = 2,
                    eval_time_s: float = 0.0) -> Checkpoint:  # fmt: skip
    """Save the model, the replay buffer (off-policy algorithms) and the obs statistics.

    ``wall_time_s`` and ``eval_time_s`` (the part spent evaluating) go into its ``.json``.
    """
    stem = _stem(run_dir, algo, int(model.num_timesteps))
    replay = norm = None
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        replay = atomic_save(model.save_replay_buffer, Path(f"{stem}_replay_buffer.pkl"))
    if vec_normalize is not None:
        norm = atomic_save(vec_normalize.save, Path(f"{stem}_vecnormalize.pkl"))
    path = atomic_save(model.save, Path(f"{stem}.zip"))
    info = {"steps": int(model.num_timesteps), "model": path.name, "wall_time_s": wall_time_s,
            "eval_time_s": eval_time_s, "replay_buffer": replay and replay.name,
            "vecnormalize": norm and norm.name}  # fmt: skip
    write_json(Path(f"{stem}.json"), info)
    _prune(run_dir, algo, keep)
    return Checkpoint(info["steps"], path, replay, norm, wall_time_s, eval_time_s)


def checkpoints(run_dir: str | os.PathLike[str], algo: str) -> list[Checkpoint]:
    """The complete checkpoints of a run, oldest first."""
    folder = Path(run_dir) / CHECKPOINT_DIR
    found = []
    for meta_path in sorted(folder.glob(f"{algo}_*_steps.json")):
        info = json.loads(meta_path.read_text())

        def file(key: str, info: dict[str, Any] = info) -> Path | None:
            return folder / info[key] if info.get(key) else None

        found.append(Checkpoint(int(info["steps"]), folder / info["model"], file("replay_buffer"),
                                file("vecnormalize"), float(info["wall_time_s"]),
                                float(info.get("eval_time_s", 0.0))))  # fmt: skip
    return sorted(found, key=lambda c: c.steps)


def latest_checkpoint(run_dir: str | os.PathLike[str], algo: str) -> Checkpoint | None:
    """The run's last complete checkpoint, or None."""
    found = checkpoints(run_dir, algo)
    return found[-1] if found else None


def _prune(run_dir: Path, algo: str, keep: int) -> None:
    for old in checkpoints(run_dir, algo)[:-keep]:
        stem = _stem(run_dir, algo, old.steps)
        Path(f"{stem}.json").unlink(missing_ok=True)  # first: the checkpoint is no longer listed
        for path in (old.model, old.replay_buffer, old.vec_normalize):
            if path is not None:
                path.unlink(missing_ok=True)


class EvaluationLog:
    """The evaluations of a run, kept in ``evaluations.csv``/``.json`` after each one.

    Args:
        run_dir: The run folder.
        resume_at: When resuming from a checkpoint at this step count, rows after it (of a
            model state that was lost) are dropped; None starts a new log.
    """

    def __init__(self, run_dir: Path, resume_at: int | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.rows: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        path = self.run_dir / f"{EVALUATIONS}.json"
        if resume_at is not None and path.is_file():
            data = json.loads(path.read_text())
            self.rows = [r for r in data.get("rows", []) if r["timesteps"] <= resume_at]
            self.best = data.get("best")

    @staticmethod
    def score(row: dict[str, Any]) -> tuple[float, float]:
        """What ranks evaluations: the success rate, then the mean return."""
        return float(row["success_rate"]), float(row["return_mean"])

    def add(self, row: dict[str, Any]) -> bool:
        """Record one evaluation; True when it is the best so far."""
        self.rows.append(row)
        is_best = self.best is None or self.score(row) > self.score(self.best)
        if is_best:
            self.best = row
        write_csv(self.run_dir / f"{EVALUATIONS}.csv", self.rows)
        write_json(self.run_dir / f"{EVALUATIONS}.json", {"rows": self.rows, "best": self.best})
        return is_best


def command_line(argv: Sequence[str] | None) -> list[str]:
    """The command that started the run (``sys.argv`` when not given)."""
    import sys

    return list(sys.argv if argv is None else argv)
