"""Train, save, load and evaluate stable-baselines3 policies on NeedleInsert-v0.

Needs the ``rl`` extra (stable-baselines3, torch). A training config (``configs/train/*.yaml``)
names the algorithm, the environment's keyword arguments and the algorithm's hyperparameters::

    from agents.sb3 import load_train_config, train
    model_path = train(load_train_config("configs/train/ppo.yaml"), "runs/ppo")

A saved policy is a zip that SB3 reads, plus ``<name>.json`` beside it recording the algorithm
and the environment it was trained on, so that :func:`load` and the benchmark rebuild both.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from needle_gym.config import read_yaml
from needle_gym.evaluation.runner import EVAL_SEED_BASE
from needle_gym.io import atomic_write

ENV_ID = "needle_gym:NeedleInsert-v0"  # "module:id": subprocess workers import the package
ALGORITHMS = ("ppo", "sac", "td3")  # the SB3 algorithms a training config may name


def _algorithms() -> dict[str, type]:
    from stable_baselines3 import PPO, SAC, TD3

    return dict(zip(ALGORITHMS, (PPO, SAC, TD3), strict=True))


@dataclass(frozen=True)
class TrainConfig:
    """What to train: algorithm, length, parallel envs, the env's kwargs, hyperparameters."""

    algo: str
    total_timesteps: int
    n_envs: int = 1
    seed: int = 0
    env: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo={self.algo!r}: expected one of {', '.join(ALGORITHMS)}")
        if not (isinstance(self.total_timesteps, int) and self.total_timesteps >= 1):
            raise ValueError(f"total_timesteps={self.total_timesteps!r}: expected an int >= 1")
        if not (isinstance(self.n_envs, int) and 1 <= self.n_envs <= 64):
            raise ValueError(f"n_envs={self.n_envs!r}: expected an int in [1, 64]")
        # training and its evaluations (seed + 10_000, see needle-gym train) stay below the
        # benchmark's evaluation seeds
        limit = EVAL_SEED_BASE - 20_000
        if not (isinstance(self.seed, int) and 0 <= self.seed < limit):
            raise ValueError(f"seed={self.seed!r}: training seeds are 0..{limit - 1} (the "
                             "benchmark evaluates on seeds from 1,000,000,000)")  # fmt: skip


def load_train_config(path: str | os.PathLike[str], **overrides: Any) -> TrainConfig:
    """Read a training YAML; keyword overrides replace top-level keys."""
    data = {**read_yaml(path), **{k: v for k, v in overrides.items() if v is not None}}
    allowed = set(TrainConfig.__dataclass_fields__)
    unknown = sorted(set(data) - allowed)
    if unknown:
        keys = ", ".join(sorted(allowed))
        raise ValueError(f"{path}: unknown key {unknown[0]!r}; allowed: {keys}")
    return TrainConfig(**data)


def make_vec_env(env_kwargs: dict[str, Any], n_envs: int, seed: int) -> Any:
    """SB3 vector env: one process per env when there are several."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    return sb3_make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs,
                            vec_env_cls=vec_cls)  # fmt: skip


def _progress_callback(total: int) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback

    class TqdmCallback(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, desc="training", unit="step", file=sys.stderr)

        def _on_step(self) -> bool:
            self.bar.n = self.num_timesteps
            self.bar.refresh()
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return TqdmCallback()


def train(cfg: TrainConfig, out_dir: str | os.PathLike[str]) -> Path:
    """Train a policy and save it as ``out_dir/<algo>.zip`` with its ``.json`` metadata."""
    algo_cls = _algorithms()[cfg.algo]
    venv = make_vec_env(cfg.env, cfg.n_envs, cfg.seed)
    try:
        model = algo_cls("MlpPolicy", venv, seed=cfg.seed, device="cpu", **cfg.hyperparams)
        model.learn(total_timesteps=cfg.total_timesteps,
                    callback=_progress_callback(cfg.total_timesteps))  # fmt: skip
    finally:
        venv.close()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{cfg.algo}.zip"
    tmp = out / f".{cfg.algo}.tmp.zip"
    model.save(tmp)
    os.replace(tmp, path)
    meta = {"algo": cfg.algo, "env": cfg.env, "total_timesteps": cfg.total_timesteps,
            "seed": cfg.seed}  # fmt: skip
    atomic_write(path.with_suffix(".json"), json.dumps(meta, indent=1))
    return path


def load(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """Load a saved policy and its metadata (algorithm, env kwargs)."""
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file():
        raise FileNotFoundError(f"no saved policy at {path}")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} is missing: it says which algorithm made {path}")
    meta = json.loads(meta_path.read_text())
    return _algorithms()[meta["algo"]].load(path, device="cpu"), meta


def evaluate(model: Any, env_kwargs: dict[str, Any], n_episodes: int, seed: int = 0):
    """Mean and std of the episode return with SB3's ``evaluate_policy``."""
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = make_vec_env(env_kwargs, 1, seed)
    try:
        return evaluate_policy(model, venv, n_eval_episodes=n_episodes, deterministic=True)
    finally:
        venv.close()
