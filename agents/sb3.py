"""Train, save, load and evaluate stable-baselines3 policies on NeedleInsert-v0.

Needs the ``rl`` extra (stable-baselines3, torch). A training config names the algorithm, the
env's keyword arguments (``scenario`` among them), the evaluation env, the hyperparameters and
how often to evaluate and checkpoint; the shipped ones are ``configs/train/<algo>/<scenario>.yaml``
(rl-zoo style, :func:`resolve_train_config`)::

    from needle_gym_agents.sb3 import resolve_train_config
    from needle_gym_agents.trainer import train
    model_path = train(resolve_train_config("ppo", "moving_target"), "runs/ppo")

A saved policy is a zip that SB3 reads, plus ``<name>.json`` beside it recording the algorithm,
the env it was trained on (``env``, with ``control_mode``), the resolved config, the command
line, the git commit, versions, steps and wall time, so that :func:`load` and the benchmark
rebuild both. The run folder's other files are described in :mod:`needle_gym_agents.training`.
"""

from __future__ import annotations

import copy
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from needle_gym.config import config_dir, read_yaml
from needle_gym.envs.scenarios import get_scenario
from needle_gym.seeds import SPLIT_END, blocks, check_split, split_of
from needle_gym_agents.callbacks import CheckpointSettings, EvalSettings
from needle_gym_agents.features import Featurizer, check_features
from needle_gym_agents.imitation import ImitationSettings
from needle_gym_agents.mixture import make_training_env
from needle_gym_agents.pd import one_state
from needle_gym_agents.residual import (
    base_agent,
    check_residual_scale,
    reset_base,
    residual_action,
    wrap_for_policy,
)

# the SB3 algorithms a training config may name; recurrent_ppo is sb3-contrib's RecurrentPPO
# (an LSTM policy: the `contrib` extra)
ALGORITHMS = ("ppo", "sac", "td3", "recurrent_ppo")
RECURRENT = ("recurrent_ppo",)
MAX_ENVS = 64  # training envs n reset with seeds seed .. seed + n - 1 (SB3's vector env)
# training's evaluations run on the tune split's last block, the same episodes for every run
EVAL_BLOCK = blocks("tune") - 1


def algorithm_class(algo: str) -> Any:
    """The SB3 class of ``algo`` (its constructor and ``load``).

    Raises:
        ImportError: ``recurrent_ppo`` without sb3-contrib installed (the message says how).
    """
    if algo in RECURRENT:
        try:
            from sb3_contrib import RecurrentPPO
        except ImportError:
            raise ImportError("algo=recurrent_ppo needs sb3-contrib: pip install "
                              "'needle_gym[contrib]'") from None  # fmt: skip
        return RecurrentPPO
    from stable_baselines3 import PPO, SAC, TD3

    return {"ppo": PPO, "sac": SAC, "td3": TD3}[algo]


@dataclass(frozen=True)
class TrainConfig:
    """What to train: algorithm, length, envs, evaluation, checkpoints, hyperparameters.

    Attributes:
        algo: ``ppo``, ``sac`` or ``td3``.
        total_timesteps: Training steps, all envs together.
        n_envs: Parallel training envs (one process each when more than one).
        seed: The training seed, in the train split (:mod:`needle_gym.seeds`); the training
            envs reset with seeds from it, every one of them in the train split.
        env: ``gym.make`` keyword arguments of the training env (``scenario``, ``medium``, ...);
            a list of scenarios (and ``scenario_weights``) draws each episode from one of them
            (:mod:`needle_gym_agents.mixture`).
        eval_env: Those of the evaluation env; None: the image loop of ``env``
            (:func:`image_loop_kwargs`).
        policy: The SB3 policy class name.
        features: What the policy sees: None, the state vector; or a name in
            :data:`needle_gym_agents.features.FEATURES` (``relative``: with the errors PD acts on;
            ``motion``: also a breathing target's dwell points, from the episode's history).
        residual: None, the policy's action is the command; ``pd``, ``dwell`` or
            ``mode_classical`` (the mode's tuned pick), it is added to that controller's
            (residual learning, :class:`~needle_gym_agents.residual.ResidualOnBase`).
        imitate: None; or :class:`~needle_gym_agents.imitation.ImitationSettings` as a mapping
            (``expert``, ``rounds``, ``steps``, ...): the policy first imitates that controller
            (DAgger on the training envs), then RL trains it (PPO only).
        normalize: Wrap the training envs in ``VecNormalize`` (True, or its keyword arguments).
        eval: :class:`~needle_gym_agents.callbacks.EvalSettings` as a mapping (``freq``,
            ``episodes``, ...).
        checkpoint: :class:`~needle_gym_agents.callbacks.CheckpointSettings` as a mapping
            (``freq``, ``keep``).
        hyperparams: The algorithm's keyword arguments (``policy_kwargs.activation_fn`` may be a
            name: ``tanh``, ``relu``, ...).
        max_wall_s: Stop training after this much wall time (None: at ``total_timesteps``
            only); the run then saves, evaluates and ships as if it had reached them.
    """

    algo: str
    total_timesteps: int
    n_envs: int = 1
    seed: int = 0
    env: dict[str, Any] = field(default_factory=dict)
    eval_env: dict[str, Any] | None = None
    policy: str = "MlpPolicy"
    features: str | None = None
    residual: str | None = None
    residual_scale: float = 1.0
    imitate: dict[str, Any] | None = None
    normalize: bool | dict[str, Any] = False
    eval: dict[str, Any] = field(default_factory=dict)
    checkpoint: dict[str, Any] = field(default_factory=dict)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    max_wall_s: float | None = None

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo={self.algo!r}: expected one of {', '.join(ALGORITHMS)}")
        if not (isinstance(self.total_timesteps, int) and self.total_timesteps >= 1):
            raise ValueError(f"total_timesteps={self.total_timesteps!r}: expected an int >= 1")
        if self.max_wall_s is not None and not (isinstance(self.max_wall_s, int | float)
                                                and self.max_wall_s > 0):  # fmt: skip
            raise ValueError(f"max_wall_s={self.max_wall_s!r}: expected seconds > 0 or null")
        if not (isinstance(self.n_envs, int) and 1 <= self.n_envs <= MAX_ENVS):
            raise ValueError(f"n_envs={self.n_envs!r}: expected an int in [1, {MAX_ENVS}]")
        # every training env's seed (seed .. seed + n_envs - 1) stays in the train split
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed={self.seed!r}: expected an int >= 0")
        try:
            check_split(split_of(self.seed + MAX_ENVS - 1), ("train",), "training")
        except ValueError as exc:
            raise ValueError(f"seed={self.seed}: training seeds are the train split's, "
                             f"0..{SPLIT_END['train'] - MAX_ENVS} ({exc})") from None
        for name in ("env", "hyperparams", "eval", "checkpoint"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"{name}={getattr(self, name)!r}: expected a mapping")
        if self.eval_env is not None and not isinstance(self.eval_env, dict):
            raise ValueError(f"eval_env={self.eval_env!r}: expected a mapping or null")
        if not isinstance(self.normalize, bool | dict):
            raise ValueError(f"normalize={self.normalize!r}: expected true, false or a mapping")
        check_features(self.features)
        if self.residual is not None:
            base_agent(self.residual, "velocity")  # raises on an unknown base
        check_residual_scale(self.residual_scale)
        EvalSettings.from_dict(self.eval)  # raises on a bad key or value
        CheckpointSettings.from_dict(self.checkpoint)
        if self.imitate is not None:
            self.imitation_settings.check_config(self.algo, self.features, self.residual,
                                                 self.residual_scale)  # fmt: skip

    @property
    def imitation_settings(self) -> Any:
        """The ``imitate:`` section, validated (None: no imitation)."""
        if self.imitate is None:
            return None
        if not isinstance(self.imitate, dict):
            raise ValueError(f"imitate={self.imitate!r}: expected a mapping or null")

        return ImitationSettings.from_dict(self.imitate)

    @property
    def eval_settings(self) -> EvalSettings:
        """The ``eval:`` section, validated."""
        return EvalSettings.from_dict(self.eval)

    @property
    def checkpoint_settings(self) -> CheckpointSettings:
        """The ``checkpoint:`` section, validated."""
        return CheckpointSettings.from_dict(self.checkpoint)

    @property
    def eval_env_kwargs(self) -> dict[str, Any]:
        """The evaluation env's keyword arguments (the image loop of ``env`` by default)."""
        return (
            copy.deepcopy(self.eval_env)
            if self.eval_env is not None
            else image_loop_kwargs(self.env)
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data, as a training YAML holds it."""
        return asdict(self)


def image_loop_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The same env with the default sensing (the image loop): ``sensing`` keys dropped."""
    out = copy.deepcopy(env_kwargs)
    out.pop("sensing", None)
    if isinstance(out.get("env"), dict):
        out["env"].pop("sensing", None)
    return out


def load_train_config(path: str | os.PathLike[str], **overrides: Any) -> TrainConfig:
    """Read a training YAML; keyword overrides (not None) replace top-level keys."""
    data = {**read_yaml(path), **{k: v for k, v in overrides.items() if v is not None}}
    allowed = set(TrainConfig.__dataclass_fields__)
    unknown = sorted(set(data) - allowed)
    if unknown:
        keys = ", ".join(sorted(allowed))
        raise ValueError(f"{path}: unknown key {unknown[0]!r}; allowed: {keys}")
    try:
        return TrainConfig(**data)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def train_config_dir() -> Path:
    """The folder of the shipped training configs (``configs/train``)."""
    return config_dir() / "train"


def train_config_path(algo: str, scenario: str = "default") -> Path:
    """``configs/train/<algo>/<scenario>.yaml``, or the algorithm's default.yaml when the
    scenario has no file of its own (:func:`resolve_train_config` then sets the scenario).

    Raises:
        ValueError: an unknown algorithm, or an algorithm without a default.yaml.
    """
    if algo not in ALGORITHMS:
        raise ValueError(f"algo={algo!r}: expected one of {', '.join(ALGORITHMS)}")
    own = train_config_dir() / algo / f"{scenario}.yaml"
    if own.is_file():
        return own
    default = train_config_dir() / algo / "default.yaml"
    if not default.is_file():
        raise ValueError(f"no training config for algo={algo!r}: {default} is missing")
    return default


def resolve_train_config(algo: str, scenario: str = "default", **overrides: Any) -> TrainConfig:
    """The shipped training config of ``algo`` for ``scenario`` (a name or a scenario YAML).

    A scenario without its own file gets ``<algo>/default.yaml`` with ``env.scenario`` (and
    ``eval_env.scenario``, if set) replaced by it.

    Raises:
        ValueError: an unknown algorithm or scenario (the message lists the known ones).
    """

    get_scenario(scenario)  # an unknown name fails here, listing the shipped ones
    path = train_config_path(algo, scenario)
    cfg = load_train_config(path, **overrides)
    if path.stem == scenario:
        return cfg
    eval_env = None if cfg.eval_env is None else {**cfg.eval_env, "scenario": scenario}
    return replace(cfg, env={**cfg.env, "scenario": scenario}, eval_env=eval_env)


def make_vec_env(env_kwargs: dict[str, Any], n_envs: int, seed: int,
                 features: str | None = None, residual: str | None = None,
                 residual_scale: float = 1.0) -> Any:  # fmt: skip
    """SB3 vector env: one process per env when there are several, each as the policy sees it
    (:func:`~needle_gym_agents.residual.wrap_for_policy`); a list of scenarios makes each a
    :class:`~needle_gym_agents.mixture.ScenarioMixture`."""
    from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    vec_cls = SubprocVecEnv if n_envs > 1 else DummyVecEnv
    wrapper = dict(wrapper_class=wrap_for_policy,
                   wrapper_kwargs={"features": features, "residual": residual,
                                   "residual_scale": residual_scale})  # fmt: skip
    return sb3_make_vec_env(make_training_env, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs,
                            vec_env_cls=vec_cls, **wrapper)  # fmt: skip


class LoadedPolicy:
    """A saved policy as an agent: the observation goes through the policy's feature set and
    its ``VecNormalize`` statistics (if it was trained with them), then the model predicts; a
    residual policy's prediction is added to its base controller's action."""

    def __init__(self, model: Any, features: str | None = None, vec_normalize: Any = None,
                 base: Any = None, residual_scale: float = 1.0) -> None:  # fmt: skip
        self.model, self.features, self.vec_normalize = model, features, vec_normalize
        self.base, self.residual_scale = base, check_residual_scale(residual_scale)
        self.featurizer = Featurizer(features)
        # an LSTM policy (recurrent_ppo) carries its hidden state from step to step
        self.recurrent = hasattr(getattr(model, "policy", None), "lstm_actor")
        self._lstm_state: Any = None

    @property
    def stateful(self) -> bool:
        """Whether it keeps an episode's history (its features', its base's or its LSTM's):
        then it acts on one env's observations one at a time, and refuses a batch."""
        return (self.featurizer.stateful or self.recurrent
                or bool(getattr(self.base, "stateful", False)))  # fmt: skip

    def reset(self) -> None:
        """A new episode starts (features with a history forget it, a stateful base, an LSTM's
        state; the runner calls this)."""
        self.featurizer.reset()
        reset_base(self.base)
        self._lstm_state = None

    def prepare(self, observation: Any) -> Any:
        """The model's input for a raw state observation (one or a batch)."""
        obs = self.featurizer(observation) if self.features else observation
        return self.vec_normalize.normalize_obs(obs) if self.vec_normalize is not None else obs

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[Any, Any]:  # fmt: skip
        if episode_start is not None and np.any(episode_start):
            self.reset()
        if self.recurrent and state is None:
            one_state(observation, "a recurrent policy")  # its LSTM holds one stream's state
            # the runner passes no state: the LSTM's own, started afresh at reset()
            start = np.array([self._lstm_state is None])
            action, self._lstm_state = self.model.predict(
                self.prepare(observation), self._lstm_state, start, deterministic)
        else:
            action, state = self.model.predict(self.prepare(observation), state, episode_start,
                                               deterministic)  # fmt: skip
        if self.base is not None:
            action = residual_action(self.base, observation, action, self.residual_scale)
        return action, state

    def __getattr__(self, name: str) -> Any:  # policy, observation_space, ...
        return getattr(self.model, name)


def load(path: str | os.PathLike[str]) -> tuple[LoadedPolicy, dict[str, Any]]:
    """Load a saved policy and its metadata (algorithm, env kwargs, features, ...).

    The policy comes back as a :class:`LoadedPolicy` that takes the raw state observation:
    it applies the features the policy was trained on and the saved observation statistics.
    """
    import json

    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file():
        raise FileNotFoundError(f"no saved policy at {path}")
    if not meta_path.is_file():
        raise FileNotFoundError(f"{meta_path} is missing: it says which algorithm made {path}")
    meta = json.loads(meta_path.read_text())
    model = algorithm_class(meta["algo"]).load(path, device="cpu")
    stats = (
        _load_obs_statistics(path.parent / meta["vecnormalize"])
        if meta.get("vecnormalize")
        else None
    )
    residual = meta.get("residual")
    mode = meta["env"].get("control_mode", "velocity")
    base = base_agent(residual, mode, meta.get("residual_base")) if residual else None
    return LoadedPolicy(model, meta.get("features"), stats, base,
                        meta.get("residual_scale", 1.0)), meta  # fmt: skip


def _load_obs_statistics(path: Path) -> Any:
    import pickle

    with open(path, "rb") as fh:
        vec_normalize = pickle.load(fh)  # VecNormalize.save pickles it without its venv
    vec_normalize.training = False
    return vec_normalize


def evaluate(model: Any, env_kwargs: dict[str, Any], n_episodes: int, seed: int = 0):
    """Mean and std of the episode return with SB3's ``evaluate_policy``."""
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = make_vec_env(env_kwargs, 1, seed)
    try:
        return evaluate_policy(model, venv, n_eval_episodes=n_episodes, deterministic=True)
    finally:
        venv.close()
