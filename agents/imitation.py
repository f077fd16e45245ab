"""A warm start for a learned policy: imitate an expert controller first, then let RL go on.

PPO from scratch does not find what the ``dwell`` rule does on a breathing target (wait for one
breath, then park the tip where the target dwells): 500k steps of PPO with the very features the
rule uses reached 0.57 of the image-loop moving_target episodes, the rule 0.87. Imitation gives
the policy the rule's behaviour in a few minutes; RL then trains from there (Ross et al. 2011,
DAgger; Rajeswaran et al. 2018 and Uchendu et al. 2023 start RL from demonstrations the same way).

DAgger, on the training envs: in round ``i`` of ``rounds`` the expert drives each step with
probability ``1 - i / (rounds - 1)`` (all of round 0, none of the last), the policy otherwise;
every observation is labelled with the expert's action, and after each round the policy's mean
action is fitted to all labels so far (mean squared error). So the policy also learns what the
expert does in the states its own mistakes lead to. For PPO the value network is then fitted to
the discounted returns of the last round (the policy's own rollouts), so that PPO's first
advantages are not those of an untrained critic.

The expert labels from the features alone: ``dwell`` needs ``features: motion`` (its history is
in them). A residual policy on PD learns the expert's action minus PD's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from needle_gym.envs.observation import OBS_NAMES
from needle_gym.progress import ProgressReporter
from needle_gym_agents.dwell import DwellAgent, actions_from_features
from needle_gym_agents.pd import PDAgent
from needle_gym_agents.settings import check_int, settings_from

EXPERTS = ("dwell",)  # controllers a policy may imitate (their features: EXPERT_FEATURES)
EXPERT_FEATURES = {"dwell": "motion"}


@dataclass(frozen=True)
class ImitationSettings:
    """The ``imitate:`` section of a training config.

    Attributes:
        expert: The controller imitated (``dwell``).
        rounds: DAgger rounds (>= 2: the first is the expert's, the last the policy's).
        steps: Env steps per round, all envs together.
        epochs: Passes over the labels after each round.
        batch_size: Labels per gradient step.
        learning_rate: Adam's step size for the fit.
        fit_value: Also fit the value network (PPO) to the last round's returns.
    """

    expert: str = "dwell"
    rounds: int = 4
    steps: int = 20_000
    epochs: int = 10
    batch_size: int = 256
    learning_rate: float = 1e-3
    fit_value: bool = True

    def __post_init__(self) -> None:
        if self.expert not in EXPERTS:
            known = ", ".join(EXPERTS)
            raise ValueError(f"imitate.expert={self.expert!r}: expected one of {known}")
        check_int(self.rounds, "imitate.rounds", 2, 100)
        check_int(self.steps, "imitate.steps", 1, 10**8)
        check_int(self.epochs, "imitate.epochs", 1, 1000)
        check_int(self.batch_size, "imitate.batch_size", 1, 10**6)
        rate = self.learning_rate
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 < rate < 1:
            raise ValueError(f"imitate.learning_rate={rate!r}: expected a number in (0, 1)")
        if not isinstance(self.fit_value, bool):
            raise ValueError(f"imitate.fit_value={self.fit_value!r}: expected true or false")

    @classmethod
    def from_dict(cls, data: Any) -> ImitationSettings:
        """From the config's ``imitate:`` mapping (missing keys take the defaults)."""
        return settings_from(cls, data, "imitate")

    def check_config(self, algo: str, features: str | None, residual: str | None,
                     residual_scale: float = 1.0) -> None:  # fmt: skip
        """Raise a clear error for a training config this imitation cannot serve."""
        if algo != "ppo":
            raise ValueError(f"imitate: only ppo policies are warm-started (algo={algo!r}: "
                             "an untrained critic would undo the fit at once)")  # fmt: skip
        need = EXPERT_FEATURES[self.expert]
        if features != need:
            raise ValueError(f"imitate.expert={self.expert!r} labels from features {need!r}; "
                             f"the config has features={features!r}")  # fmt: skip
        if residual not in (None, "pd"):
            raise ValueError(f"imitate: residual={residual!r}: expected null or pd (a residual "
                             f"on {residual!r} imitating it would learn zero)")  # fmt: skip
        if residual_scale != 1.0:
            raise ValueError(f"imitate: residual_scale={residual_scale}: the labels are the "
                             "expert's action minus the base's, unscaled: expected 1")  # fmt: skip


def expert_labeller(settings: ImitationSettings, control_mode: str,
                    residual: str | None) -> Callable[[np.ndarray], np.ndarray]:  # fmt: skip
    """A function from raw feature rows (n, F) to the action the policy should output there:
    the expert's, minus the residual base's when the policy is a residual."""

    gains = DwellAgent.from_config(control_mode).gains
    base = None
    if residual == "pd":

        base = PDAgent.from_config(control_mode)

    def label(features: np.ndarray) -> np.ndarray:
        expert = actions_from_features(features, gains)
        if base is None:
            return expert
        # the base sees the raw state observation: the features begin with it
        obs = np.asarray(features[:, : len(OBS_NAMES)], dtype=np.float64)
        base_action = np.stack([base.predict(row)[0] for row in obs])
        # what the policy's action space allows (the sum is clipped again in the env)
        return np.clip(expert - base_action, -1.0, 1.0).astype(np.float32)

    return label


class Rollouts:
    """The labelled observations of all rounds (raw, unnormalized features)."""

    def __init__(self) -> None:
        self.features: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []

    def add(self, features: np.ndarray, labels: np.ndarray) -> None:
        self.features.append(np.asarray(features, dtype=np.float32))
        self.labels.append(np.asarray(labels, dtype=np.float32))

    def __len__(self) -> int:
        return sum(len(x) for x in self.labels)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self.features), np.concatenate(self.labels)


def expert_share(round_index: int, rounds: int) -> float:
    """The probability that the expert drives a step in a round (1 first, 0 last)."""
    return 1.0 - round_index / (rounds - 1)


def imitate(model: Any, venv: Any, settings: ImitationSettings,
            label: Callable[[np.ndarray], np.ndarray],
            seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Run DAgger on ``venv`` (SB3's vector env, VecNormalize or not) into ``model`` (PPO).

    Returns:
        What it did: the env steps, per round the expert's share, the labels so far and the
        fit's last loss, and the value fit's loss.
    """
    rng = np.random.default_rng(seed)
    data, summary = Rollouts(), {"per_round": [], "steps": 0}
    reporter = ProgressReporter(settings.rounds * settings.steps, desc="imitation")
    obs = venv.reset()
    try:
        for i in range(settings.rounds):
            share = expert_share(i, settings.rounds)
            obs, returns_data = _collect(model, venv, obs, settings.steps, share, label, data,
                                         rng, reporter)  # fmt: skip
            policy_loss = fit_policy(model, venv, *data.arrays(), settings, rng)
            row = {"expert_share": share, "labels": len(data), "policy_loss": policy_loss}
            summary["per_round"].append(row)
        summary["steps"] = int(reporter.n)
        if settings.fit_value:
            summary["value_loss"] = fit_value(model, venv, *returns_data, settings, rng)
    finally:
        reporter.close()
    return summary


def _raw(venv: Any, obs: np.ndarray) -> np.ndarray:
    """The features before VecNormalize scaled them."""
    return venv.get_original_obs() if hasattr(venv, "get_original_obs") else obs


def _collect(model: Any, venv: Any, obs: np.ndarray, steps: int, share: float,
             label: Callable[[np.ndarray], np.ndarray], data: Rollouts,
             rng: np.random.Generator, reporter: ProgressReporter) -> tuple[Any, Any]:  # fmt: skip
    """One round: ``steps`` env steps, the expert driving a share of them, all labelled into
    ``data``. Returns the last observation and the round's (features, rewards, dones, last
    features) for the value fit (the features are the round's rows of ``data``)."""
    n_envs, start = venv.num_envs, len(data.features)
    rewards, dones = [], []
    for _ in range(max(1, steps // n_envs)):
        raw = _raw(venv, obs)
        expert = label(raw)
        data.add(raw, expert)
        own = model.predict(obs, deterministic=True)[0]
        drive = rng.random(n_envs) < share
        action = np.where(drive[:, None], expert, own).astype(np.float32)
        obs, reward, done, _ = venv.step(action)
        rewards.append(np.asarray(reward, dtype=np.float64))
        dones.append(np.asarray(done, dtype=bool))
        reporter.update(reporter.n + n_envs)
    features = np.stack(data.features[start:])
    return obs, (features, np.stack(rewards), np.stack(dones), _raw(venv, obs))


def _normalize(venv: Any, features: np.ndarray) -> np.ndarray:
    return venv.normalize_obs(features) if hasattr(venv, "normalize_obs") else features


def fit_policy(model: Any, venv: Any, features: np.ndarray, labels: np.ndarray,
               settings: ImitationSettings, rng: np.random.Generator) -> float:  # fmt: skip
    """Fit the policy's mean action to the labels; the mean loss of the last epoch."""
    import torch

    policy = model.policy
    x = torch.as_tensor(_normalize(venv, features), dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)

    def loss(batch: np.ndarray) -> Any:
        mean = policy.get_distribution(x[batch]).distribution.mean
        return torch.nn.functional.mse_loss(mean, y[batch])

    policy.set_training_mode(True)
    try:
        return _fit(policy, loss, len(x), settings, rng, value=False)
    finally:
        policy.set_training_mode(False)


def fit_value(model: Any, venv: Any, features: np.ndarray, rewards: np.ndarray,
              dones: np.ndarray, last: np.ndarray, settings: ImitationSettings,
              rng: np.random.Generator) -> float:  # fmt: skip
    """Fit the value network to the discounted returns of one round (bootstrapped at its end by
    the value network itself); the mean loss of the last epoch."""
    import torch

    policy, gamma = model.policy, float(model.gamma)
    with torch.no_grad():
        tail = policy.predict_values(torch.as_tensor(_normalize(venv, last), dtype=torch.float32))
    returns = discounted_returns(rewards, dones, tail.numpy()[:, 0], gamma)
    x = torch.as_tensor(_normalize(venv, features.reshape(-1, features.shape[-1])),
                        dtype=torch.float32)  # fmt: skip
    y = torch.as_tensor(returns.reshape(-1, 1), dtype=torch.float32)

    def loss(batch: np.ndarray) -> Any:
        return torch.nn.functional.mse_loss(policy.predict_values(x[batch]), y[batch])

    return _fit(policy, loss, len(x), settings, rng, value=True)


def _fit(policy: Any, loss: Callable[[np.ndarray], Any], n: int, settings: ImitationSettings,
         rng: np.random.Generator, value: bool) -> float:  # fmt: skip
    """Adam on the actor's parameters (or the critic's, ``value``) over ``settings.epochs``
    shuffled passes of ``n`` samples; the mean loss of the last pass."""
    import torch

    params = [p for name, p in policy.named_parameters() if _is_value_param(name) == value]
    optimizer = torch.optim.Adam(params, lr=settings.learning_rate)
    loss_sum = 0.0
    for _ in range(settings.epochs):
        loss_sum = 0.0
        for batch in _batches(n, settings.batch_size, rng):
            batch_loss = loss(batch)
            optimizer.zero_grad()
            batch_loss.backward()
            optimizer.step()
            loss_sum += batch_loss.item() * len(batch)
    return loss_sum / n


def discounted_returns(rewards: np.ndarray, dones: np.ndarray, tail: np.ndarray,
                       gamma: float) -> np.ndarray:  # fmt: skip
    """Returns of (T, n_envs) rewards: an episode ends where ``dones`` is set; the rollout's
    cut is bootstrapped with ``tail`` (n_envs)."""
    out = np.zeros_like(rewards, dtype=np.float64)
    running = np.asarray(tail, dtype=np.float64)
    for t in range(len(rewards) - 1, -1, -1):
        running = rewards[t] + gamma * running * (~dones[t])
        out[t] = running
    return out


def _is_value_param(name: str) -> bool:
    """Whether an ActorCriticPolicy parameter belongs to the critic."""
    return name.startswith(("value_net", "mlp_extractor.value_net"))


def _batches(n: int, size: int, rng: np.random.Generator) -> list[np.ndarray]:
    order = rng.permutation(n)
    return [order[i : i + size] for i in range(0, n, size)]
