"""One training run, new or resumed: envs, model, callbacks, and the files of the run folder.

Use it through :func:`train` and :func:`resume`; the folder's layout is in
:mod:`needle_gym_agents.training`.
"""

from __future__ import annotations

import copy
import json
import os
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from needle_gym.envs.surrogate import surrogate_identity
from needle_gym.envs.task import REWARD_VERSION
from needle_gym.io import atomic_write, write_json
from needle_gym.seeds import SPLIT_END, split_seed
from needle_gym_agents.callbacks import (
    checkpoint_callback,
    eval_callback,
    progress_callback,
    run_episodes,
    wall_clock_callback,
)
from needle_gym_agents.imitation import expert_labeller, imitate
from needle_gym_agents.mixture import make_training_env
from needle_gym_agents.residual import base_agent, base_spec
from needle_gym_agents.sb3 import (
    EVAL_BLOCK,
    MAX_ENVS,
    LoadedPolicy,
    TrainConfig,
    algorithm_class,
    load_train_config,
    make_vec_env,
)
from needle_gym_agents.training import (
    BEST,
    Checkpoint,
    EvaluationLog,
    command_line,
    git_state,
    latest_checkpoint,
    save_checkpoint,
    save_policy,
    versions,
)
from needle_gym_agents.training_plots import plot_training_curve

IMITATION_FILE = "imitation.json"  # the warm start's summary, in the run folder
ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


def tensorboard_available() -> bool:
    """Whether TensorBoard is installed (SB3 then also logs there)."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def hyperparams_for_sb3(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """YAML hyperparameters as SB3 takes them: an activation by name, ``train_freq`` a tuple."""
    out = copy.deepcopy(hyperparams)
    policy_kwargs = out.get("policy_kwargs")
    if isinstance(policy_kwargs, dict) and isinstance(policy_kwargs.get("activation_fn"), str):
        import torch.nn

        name = policy_kwargs["activation_fn"]
        if name not in ACTIVATIONS:
            raise ValueError(f"policy_kwargs.activation_fn={name!r}: expected one of "
                             f"{', '.join(ACTIVATIONS)}")  # fmt: skip
        policy_kwargs["activation_fn"] = getattr(torch.nn, ACTIVATIONS[name])
    if isinstance(out.get("train_freq"), list):
        out["train_freq"] = tuple(out["train_freq"])
    return out


def resume_seed(seed: int, steps: int) -> int:
    """The training envs' seed when a run resumes at ``steps``: fresh episodes, in range."""
    state = np.random.SeedSequence([seed, steps]).generate_state(1)[0]
    return int(state) % (SPLIT_END["train"] - MAX_ENVS)


def surrogate_of(env_kwargs: dict[str, Any]) -> dict[str, Any] | None:
    """The surrogate model the training env draws from (name, version, file hash), or None
    when it senses otherwise."""
    if sensing_of(env_kwargs) != "surrogate" and env_kwargs.get("localizer") != "surrogate":
        return None
    inner = env_kwargs.get("env") if isinstance(env_kwargs.get("env"), dict) else {}
    return surrogate_identity(str(inner.get("surrogate_model", "default")))


def sensing_of(env_kwargs: dict[str, Any]) -> str:
    """The sensing mode the env kwargs ask for (``image`` unless they say otherwise)."""
    section = env_kwargs.get("env") if isinstance(env_kwargs.get("env"), dict) else {}
    return str(env_kwargs.get("sensing", section.get("sensing", "image")))


class Trainer:
    """Trains ``cfg`` into ``run_dir``.

    Args:
        cfg: What to train.
        run_dir: The run folder.
        command: The command line to record (``sys.argv`` by default).
    """

    def __init__(self, cfg: TrainConfig, run_dir: Path, command: list[str] | None = None) -> None:
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.command = command_line(command)
        self.git = git_state()
        self.vec_normalize: Any = None
        self.imitation: dict[str, Any] | None = None  # what the warm start did (a new run)
        self.control_mode = "velocity"
        self.wall_before = self.eval_time_s = 0.0
        self.start = time.monotonic()

    def wall_time_s(self) -> float:
        """Wall time of the run so far, over all its sessions."""
        return self.wall_before + time.monotonic() - self.start

    def run(self, checkpoint: Checkpoint | None = None) -> Path:
        """Train (from ``checkpoint`` if given) to the total steps; the final policy's path."""
        self.start = time.monotonic()
        self.wall_before = checkpoint.wall_time_s if checkpoint else 0.0
        self.eval_time_s = checkpoint.eval_time_s if checkpoint else 0.0
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._write_config()
        if checkpoint is not None and (self.run_dir / IMITATION_FILE).is_file():
            self.imitation = json.loads((self.run_dir / IMITATION_FILE).read_text())
        venv = self._venv(checkpoint)
        eval_env = logger = None
        try:
            model = self._model(venv, checkpoint)
            logger = self._logger(checkpoint)
            model.set_logger(logger)
            self.log = EvaluationLog(self.run_dir, checkpoint.steps if checkpoint else None)
            eval_env = make_training_env(**self.cfg.eval_env_kwargs)
            self._check_eval_env(eval_env)
            if checkpoint is None and self.imitation is not None:
                # what the warm start alone gives: the curve's first point, and a candidate
                # for the best model (RL on the surrogate may make it worse in the image loop)
                row = {"timesteps": 0, **self.evaluate(model, eval_env)}
                self._on_evaluation(model, row)
            model.learn(total_timesteps=self.cfg.total_timesteps - model.num_timesteps,
                        callback=self._callbacks(eval_env),
                        reset_num_timesteps=checkpoint is None)  # fmt: skip
        finally:
            venv.close()
            if eval_env is not None:
                eval_env.close()
            if logger is not None:
                logger.close()  # its CSV (and TensorBoard) files
        extra = {"evaluation": self.log.rows[-1] if self.log.rows else None,
                 "best_evaluation": self.log.best}  # fmt: skip
        path = self.run_dir / f"{self.cfg.algo}.zip"
        return save_policy(model, path, self.metadata(model, extra), self.vec_normalize)

    def _check_eval_env(self, eval_env: Any) -> None:
        mode = str(eval_env.unwrapped.base_config.env.control_mode)
        if mode != self.control_mode:
            raise ValueError(f"eval_env has control_mode={mode!r}, the training env "
                             f"{self.control_mode!r}: a policy acts in one of them")  # fmt: skip

    def _write_config(self) -> None:
        head = f"# resolved training config of {self.run_dir} ({' '.join(self.command)})\n"
        text = yaml.safe_dump(self.cfg.to_dict(), sort_keys=False)
        atomic_write(self.run_dir / "config.yaml", head + text)

    def _venv(self, checkpoint: Checkpoint | None) -> Any:
        cfg = self.cfg
        seed = cfg.seed if checkpoint is None else resume_seed(cfg.seed, checkpoint.steps)
        venv = make_vec_env(cfg.env, cfg.n_envs, seed, cfg.features, cfg.residual,
                            cfg.residual_scale)  # fmt: skip
        self.control_mode = str(venv.get_attr("base_config", [0])[0].env.control_mode)
        if not cfg.normalize:
            return venv
        from stable_baselines3.common.vec_env import VecNormalize

        if checkpoint is not None and checkpoint.vec_normalize is not None:
            venv = VecNormalize.load(str(checkpoint.vec_normalize), venv)
        else:
            kwargs = cfg.normalize if isinstance(cfg.normalize, dict) else {}
            kwargs = {"gamma": cfg.hyperparams.get("gamma", 0.99), **kwargs}
            venv = VecNormalize(venv, **kwargs)
        self.vec_normalize = venv
        return venv

    def _model(self, venv: Any, checkpoint: Checkpoint | None) -> Any:
        cfg, algo_cls = self.cfg, algorithm_class(self.cfg.algo)
        if checkpoint is None:
            model = algo_cls(cfg.policy, venv, seed=cfg.seed, device="cpu",
                             **hyperparams_for_sb3(cfg.hyperparams))  # fmt: skip
            if cfg.residual is not None:
                start_as_the_base(model)
            if cfg.imitate is not None:
                self.imitation = self._imitate(model, venv)
            return model
        model = algo_cls.load(checkpoint.model, env=venv, device="cpu")
        if checkpoint.replay_buffer is not None:
            model.load_replay_buffer(checkpoint.replay_buffer)
        model.set_random_seed(resume_seed(cfg.seed, checkpoint.steps))
        return model

    def _imitate(self, model: Any, venv: Any) -> dict[str, Any]:
        """The warm start: DAgger on the training envs (:mod:`needle_gym_agents.imitation`)."""

        settings = self.cfg.imitation_settings
        label = expert_labeller(settings, self.control_mode, self.cfg.residual)
        start = time.monotonic()
        summary = imitate(model, venv, settings, label, seed=self.cfg.seed)
        summary = {**settings.__dict__, **summary, "wall_time_s": time.monotonic() - start}
        write_json(self.run_dir / IMITATION_FILE, summary)  # a resumed run's metadata reads it
        return summary

    def _logger(self, checkpoint: Checkpoint | None) -> Any:
        from stable_baselines3.common.logger import configure

        folder = self.run_dir / "logs"
        if checkpoint is not None:  # SB3's CSV writer starts its file afresh
            folder = folder / f"resumed_at_{checkpoint.steps}"
        formats = ["csv"] + (["tensorboard"] if tensorboard_available() else [])
        return configure(str(folder), formats)

    def _callbacks(self, eval_env: Any) -> list[Any]:
        evals, ckpt = self.cfg.eval_settings, self.cfg.checkpoint_settings

        def evaluate(model: Any) -> dict[str, Any]:
            return self.evaluate(model, eval_env)

        def save(model: Any) -> None:
            save_checkpoint(model, self.run_dir, self.cfg.algo, self.wall_time_s(),
                            self.vec_normalize, ckpt.keep, self.eval_time_s)  # fmt: skip

        callbacks = [progress_callback(self.cfg.total_timesteps),
                     eval_callback(evaluate, evals.freq, self._on_evaluation),
                     checkpoint_callback(ckpt.freq, save)]  # fmt: skip
        if self.cfg.max_wall_s is not None:
            callbacks.append(wall_clock_callback(self.cfg.max_wall_s, self.wall_time_s))
        return callbacks

    def evaluate(self, model: Any, env: Any) -> dict[str, Any]:
        """One evaluation of ``model`` on ``env``: the tune split's block :data:`EVAL_BLOCK`."""
        settings = self.cfg.eval_settings
        base = base_agent(self.cfg.residual, self.control_mode) if self.cfg.residual else None
        policy = LoadedPolicy(model, self.cfg.features, self.vec_normalize, base,
                              self.cfg.residual_scale)  # fmt: skip

        def predict(obs: Any) -> Any:
            return policy.predict(obs, deterministic=settings.deterministic)[0]

        seeds = [split_seed("tune", EVAL_BLOCK, i) for i in range(settings.episodes)]
        start = time.monotonic()
        row = run_episodes(predict, env, seeds, policy.reset)
        self.eval_time_s += time.monotonic() - start
        recent = [float(ep["r"]) for ep in (model.ep_info_buffer or [])]
        row["train_return_mean"] = float(np.mean(recent)) if recent else None
        row["wall_time_s"] = self.wall_time_s()
        return row

    def _on_evaluation(self, model: Any, row: dict[str, Any]) -> None:
        if self.log.add(row):
            save_policy(model, self.run_dir / f"{BEST}.zip",
                        self.metadata(model, {"evaluation": row}), self.vec_normalize)  # fmt: skip
        scenario = self.cfg.env.get("scenario") or "NeedleInsert-v0"
        title = f"{self.cfg.algo} on {scenario} (evaluated in the image loop)"
        plot_training_curve(self.log.rows, self.run_dir / "training_curve.png", title)

    def metadata(self, model: Any, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """What is saved beside a policy (``load()`` reads ``algo`` and ``env``)."""
        cfg, steps, wall = self.cfg, int(model.num_timesteps), self.wall_time_s()
        warm_start_s = self.imitation["wall_time_s"] if self.imitation else 0.0
        training_s = wall - self.eval_time_s - warm_start_s  # the RL steps' own time
        return {
            "algo": cfg.algo,
            "env": {**cfg.env, "control_mode": self.control_mode},
            "eval_env": cfg.eval_env_kwargs,
            "scenario": cfg.env.get("scenario"),
            "sensing": sensing_of(cfg.env),
            "surrogate": surrogate_of(cfg.env),
            "reward_version": REWARD_VERSION,
            "policy": cfg.policy,
            "features": cfg.features,
            "residual": cfg.residual,
            "residual_base": base_spec(cfg.residual, self.control_mode),
            "residual_scale": cfg.residual_scale,
            "imitation": self.imitation,
            "normalize": bool(cfg.normalize),
            "steps": steps,
            "total_timesteps": cfg.total_timesteps,
            "seed": cfg.seed,
            "wall_time_s": wall,
            "eval_time_s": self.eval_time_s,  # of wall_time_s: the evaluations
            "steps_per_s": steps / training_s if training_s > 0 else None,  # RL steps alone
            "n_envs": cfg.n_envs,
            "config": cfg.to_dict(),
            "command": self.command,
            "git": self.git,
            "versions": versions(),
            "tensorboard": tensorboard_available(),
            "saved_utc": datetime.now(UTC).isoformat(timespec="seconds"),
            **(extra or {}),
        }


def train(cfg: TrainConfig, out_dir: str | os.PathLike[str],
          command: list[str] | None = None) -> Path:  # fmt: skip
    """Train a policy and save it as ``out_dir/<algo>.zip`` with its ``.json`` metadata.

    Evaluates at ``cfg.eval`` intervals (and at the end) on the evaluation env, keeping
    ``best_model.zip``; checkpoints at ``cfg.checkpoint`` intervals (and at the end).

    Args:
        cfg: What to train.
        out_dir: The run folder (created if missing).
        command: The command line to record (``sys.argv`` by default).
    """
    return Trainer(cfg, Path(out_dir), command).run()


def resume(run_dir: str | os.PathLike[str], total_timesteps: int | None = None,
           command: list[str] | None = None) -> Path:  # fmt: skip
    """Continue a run from its last checkpoint to its total steps (or ``total_timesteps``).

    Reads ``run_dir/config.yaml``; the model, the replay buffer (SAC, TD3) and the VecNormalize
    statistics come from the checkpoint, the evaluation log and the best model are kept. The
    training envs restart with fresh episodes (a seed drawn from the config's and the step
    count), so a resumed run is not bit-identical to an uninterrupted one.

    Raises:
        FileNotFoundError: no config.yaml or no checkpoint in ``run_dir``.
        ValueError: the checkpoint is already at the total steps.
    """
    run_dir = Path(run_dir)
    config = run_dir / "config.yaml"
    if not config.is_file():
        raise FileNotFoundError(f"{config} is missing: is {run_dir} a needle-gym train run?")
    cfg = load_train_config(config, total_timesteps=total_timesteps)
    last = latest_checkpoint(run_dir, cfg.algo)
    if last is None:
        raise FileNotFoundError(f"no checkpoint in {run_dir / 'checkpoints'} to resume from")
    if last.steps >= cfg.total_timesteps:
        raise ValueError(f"{run_dir} is at {last.steps} steps already (total_timesteps="
                         f"{cfg.total_timesteps}); pass a larger --timesteps to go on")  # fmt: skip
    return Trainer(cfg, run_dir, command).run(last)


START_LOG_STD = -3.0  # SAC's exploration at the start: corrections of a few per cent


def start_as_the_base(model: Any, scale: float = 0.01) -> None:
    """Shrink the last layer of an off-policy actor (SAC, TD3) so that a residual policy starts
    as its base controller (a correction near zero), as PPO's own initialisation already does
    (its action layer's orthogonal gain 0.01; Johannink et al. 2019 start residuals at zero).
    A correction of random size at the start overrides the base on every step, and the policy
    spends its budget unlearning it. SAC's state-dependent log std (a layer, without gSDE)
    starts at :data:`START_LOG_STD` for the same reason; the entropy target then sets it."""
    import torch

    actor = getattr(model, "actor", None)
    mu = getattr(actor, "mu", None)
    if mu is None:
        return  # on-policy: already small at the start
    layers = [m for m in mu.modules() if isinstance(m, torch.nn.Linear)]  # mu or Sequential
    log_std = getattr(actor, "log_std", None)
    with torch.no_grad():
        layers[-1].weight.mul_(scale)
        layers[-1].bias.zero_()
        if isinstance(log_std, torch.nn.Linear):  # gSDE's log std is a parameter: left alone
            log_std.weight.mul_(scale)
            log_std.bias.fill_(START_LOG_STD)
    target = getattr(model, "actor_target", None)
    if target is not None:  # TD3's target actor starts equal to the actor
        target.load_state_dict(actor.state_dict())

