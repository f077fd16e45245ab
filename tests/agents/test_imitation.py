"""The imitation warm start: its settings, the dwell rule's labels, the returns the critic is
fitted to, and a short DAgger run that makes a PPO policy act like the rule, reproducibly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from needle_gym.envs.observation import OBS_INDEX as IDX
from needle_gym.envs.observation import OBS_NAMES
from needle_gym_agents.dwell import DwellAgent, actions_from_features
from needle_gym_agents.features import Featurizer
from needle_gym_agents.imitation import (
    ImitationSettings,
    discounted_returns,
    expert_labeller,
    expert_share,
    imitate,
)
from needle_gym_agents.sb3 import TrainConfig, load, make_vec_env
from needle_gym_agents.trainer import train

SURROGATE_MOVING = {"scenario": "moving_target", "env": {"sensing": "surrogate"}}


def test_settings_and_configs_it_cannot_serve_are_refused():
    with pytest.raises(ValueError, match="imitate.expert='pd'"):
        ImitationSettings(expert="pd")
    with pytest.raises(ValueError, match=r"imitate.rounds=1"):
        ImitationSettings(rounds=1)  # the expert's round and the policy's at least
    with pytest.raises(ValueError, match="imitate: unknown key 'round'"):
        ImitationSettings.from_dict({"round": 3})
    with pytest.raises(ValueError, match="learning_rate"):
        ImitationSettings(learning_rate=0.0)
    with pytest.raises(ValueError, match="only ppo"):
        TrainConfig(algo="sac", total_timesteps=10, features="motion", imitate={})
    with pytest.raises(ValueError, match="labels from features 'motion'"):
        TrainConfig(algo="ppo", total_timesteps=10, features="relative", imitate={})
    with pytest.raises(ValueError, match="residual='dwell'"):
        TrainConfig(algo="ppo", total_timesteps=10, features="motion", residual="dwell",
                    imitate={})  # fmt: skip
    with pytest.raises(ValueError, match="imitate=3"):
        TrainConfig(algo="ppo", total_timesteps=10, features="motion", imitate=3)


def test_the_expert_drives_the_first_round_and_none_of_the_last():
    assert [expert_share(i, 4) for i in range(4)] == pytest.approx([1.0, 2 / 3, 1 / 3, 0.0])


def test_returns_restart_at_an_episode_end_and_bootstrap_at_the_cut():
    rewards = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 1.0]])
    dones = np.array([[False, False], [True, False], [False, False]])
    out = discounted_returns(rewards, dones, tail=np.array([10.0, 0.0]), gamma=0.5)
    # env 0: the episode ends at t=1 (2 + nothing after), a new one at t=2 (3 + 0.5 * 10)
    assert out[:, 0] == pytest.approx([1 + 0.5 * 2, 2.0, 8.0])
    assert out[:, 1] == pytest.approx([0 + 0.5 * (1 + 0.5 * 1), 1 + 0.5 * 1, 1.0])


def test_the_labels_are_the_dwell_agent_s_actions_on_the_same_stream():
    agent, featurizer = DwellAgent.from_config(), Featurizer("motion")
    label = expert_labeller(ImitationSettings(), "velocity", None)
    rng = np.random.default_rng(0)
    for i in range(150):  # a target breathing past a tip that moves a little
        obs = np.zeros(len(OBS_NAMES))
        obs[IDX["target_x_mm"]] = 9 + 2 * np.sin(i * 0.05 * 2 * np.pi / 4) + rng.normal(0, 0.05)
        obs[IDX["tip_x_mm"]] = 0.02 * i
        expected = agent.predict(obs)[0]
        assert label(featurizer(obs)[None])[0] == pytest.approx(expected)
    residual = expert_labeller(ImitationSettings(), "velocity", "pd")(featurizer(obs)[None])
    assert residual.shape == (1, 1) and abs(residual[0, 0]) <= 1.0


def _policy_gap(model, venv, steps: int = 600) -> float:
    """Mean |policy - rule| over the policy's own rollout of ``steps`` steps."""
    gains, gaps, obs = DwellAgent.from_config().gains, [], venv.reset()
    for _ in range(steps):
        expert = actions_from_features(venv.get_original_obs(), gains)
        own = model.predict(obs, deterministic=True)[0]
        gaps.append(float(np.abs(own - expert).mean()))
        obs = venv.step(own)[0]
    return float(np.mean(gaps))


def test_dagger_makes_a_ppo_policy_act_like_the_rule():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env(SURROGATE_MOVING, 1, 3, "motion"))
    model = PPO("MlpPolicy", venv, seed=0, device="cpu", n_steps=64, batch_size=64)
    before = _policy_gap(model, venv)
    settings = ImitationSettings(rounds=4, steps=2000, epochs=20)
    summary = imitate(model, venv, settings, expert_labeller(settings, "velocity", None), seed=0)
    after = _policy_gap(model, venv)
    venv.close()
    assert summary["steps"] == 8000 and [r["labels"] for r in summary["per_round"]] == [
        2000, 4000, 6000, 8000]  # fmt: skip
    assert np.isfinite(summary["value_loss"])
    # the untrained policy is ~1 off the rule's saturated commands; imitated 0.2-0.5 on its own
    # rollouts (a few episodes: where it strays, it is off most)
    assert after < 0.6 * before, (before, after)


def test_a_warm_started_run_records_its_imitation_and_is_reproducible(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=64, seed=1, env=SURROGATE_MOVING,
                      eval_env={**SURROGATE_MOVING, "env": {"sensing": "surrogate",
                                                            "time_limit_s": 0.5}},
                      eval={"freq": 0, "episodes": 1}, normalize=True, features="motion",
                      imitate={"rounds": 2, "steps": 300, "epochs": 2},
                      hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1})  # fmt: skip
    paths = [train(cfg, tmp_path / name) for name in ("a", "b")]
    meta = json.loads(paths[0].with_suffix(".json").read_text())
    assert meta["imitation"]["steps"] == 600 and meta["imitation"]["expert"] == "dwell"
    assert json.loads((tmp_path / "a" / "imitation.json").read_text())["steps"] == 600
    rows = json.loads((tmp_path / "a" / "evaluations.json").read_text())["rows"]
    assert [r["timesteps"] for r in rows] == [0, 64]  # the warm start's own, then RL's
    policies = [load(p)[0] for p in paths]
    obs = np.zeros(len(OBS_NAMES))
    obs[IDX["target_x_mm"]] = 12.0
    actions = [p.predict(obs)[0] for p in policies]
    assert np.array_equal(actions[0], actions[1])
    params = [p.policy.state_dict() for p in policies]
    assert all(np.array_equal(params[0][k].numpy(), params[1][k].numpy()) for k in params[0])


def test_an_imitated_policy_ships_as_dagger_and_runs_in_velocity_scenarios(tmp_path, monkeypatch):
    from needle_gym.benchmark.report import run_benchmark
    from needle_gym.registry import agent_control_modes, make_agent
    from needle_gym_agents.shipped import ship, shipped_modes

    cfg = TrainConfig(algo="ppo", total_timesteps=64, env=SURROGATE_MOVING,
                      eval_env={**SURROGATE_MOVING, "env": {"sensing": "surrogate",
                                                            "time_limit_s": 0.5}},
                      eval={"freq": 0, "episodes": 1}, normalize=True, features="motion",
                      imitate={"rounds": 2, "steps": 200, "epochs": 1},
                      hyperparams={"n_steps": 64, "batch_size": 64, "n_epochs": 1})  # fmt: skip
    path = train(cfg, tmp_path / "run")
    models = tmp_path / "models"
    monkeypatch.setenv("NEEDLE_GYM_MODELS_DIR", str(models))
    with pytest.raises(ValueError, match=r"ppo \(imitated\) in velocity control, not dagger_f"):
        ship(path, "dagger_force")
    ship(path, "dagger_velocity")
    assert shipped_modes("dagger") == ("velocity",) and agent_control_modes("dagger") == (
        "velocity",)  # fmt: skip
    assert agent_control_modes("pd") == ("velocity", "force")
    assert agent_control_modes("dwell") == ("velocity",)
    assert agent_control_modes(f"sb3:{path}") == ("velocity",)
    assert agent_control_modes("tests.toy_agents:Nothing") is None  # only building it tells
    assert make_agent("dagger", "velocity").features == "motion"
    # the benchmark leaves out the pairs an agent cannot act in, and says so
    quick = {"env": {"sensing": "surrogate", "time_limit_s": 0.5}}
    result = run_benchmark(["default", "force"], ["pd", "dagger"], episodes=1,
                           backend="serial", progress=False, env_overrides=quick)  # fmt: skip
    assert set(result.table["force"]) == {"pd"}
    assert set(result.table["default"]) == {"pd", "dagger"}
    assert result.to_json()["not_run"] == [{"scenario": "force", "agent": "dagger", "reason":
        "dagger acts in velocity control, the scenario is in force"}]  # fmt: skip
    assert not any(r.error for r in result.records) and len(result.records) == 3
    with pytest.raises(ValueError, match="none of the chosen scenarios"):
        run_benchmark(["force"], ["pd", "dagger"], episodes=1, backend="serial",
                      progress=False, env_overrides=quick)  # fmt: skip
