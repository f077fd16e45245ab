"""SB3 policies: training configs (per algorithm and scenario), a tiny run and its folder,
save/load, and the benchmark's loader."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from needle_gym.benchmark.statistics import wilson_interval
from needle_gym.envs.observation import OBS_NAMES
from needle_gym.envs.scenarios import scenario_names
from needle_gym_agents.sb3 import (
    TrainConfig,
    image_loop_kwargs,
    load,
    load_train_config,
    resolve_train_config,
    train_config_dir,
)
from needle_gym_agents.trainer import train
from needle_gym_agents.training import git_state

# a short episode (10 steps) keeps each evaluation cheap
SHORT = {"medium": "water", "env": {"time_limit_s": 0.5}}
TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


def test_train_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn", total_timesteps=10)
    with pytest.raises(ValueError, match="total_timesteps"):
        TrainConfig(algo="ppo", total_timesteps=0)
    with pytest.raises(ValueError, match="the train split's"):  # tune and test are not training's
        TrainConfig(algo="ppo", total_timesteps=10, seed=1_000_000_000 - 10)
    with pytest.raises(ValueError, match="eval: unknown key 'every'"):
        TrainConfig(algo="ppo", total_timesteps=10, eval={"every": 5})
    with pytest.raises(ValueError, match=r"checkpoint.keep=0"):
        TrainConfig(algo="ppo", total_timesteps=10, checkpoint={"keep": 0})
    path = tmp_path / "t.yaml"
    path.write_text("algo: ppo\ntotal_timesteps: 10\nlearning_rate: 0.1\n")
    with pytest.raises(ValueError, match="unknown key 'learning_rate'"):
        load_train_config(path)


def test_shipped_train_configs_load_and_name_known_scenarios():
    for name in ("ppo", "sac"):  # the flat files of before stay valid
        cfg = load_train_config(f"configs/train/{name}.yaml", total_timesteps=5)
        assert cfg.algo == name and cfg.total_timesteps == 5
    files = sorted(train_config_dir().glob("*/*.yaml"))
    assert {f"{p.parent.name}/{p.stem}" for p in files} >= {
        "ppo/default", "ppo/moving_target", "ppo/force", "sac/default", "sac/moving_target",
        "sac/force"}  # fmt: skip
    for path in files:
        cfg = load_train_config(path)
        assert cfg.algo == path.parent.name
        if isinstance(cfg.env["scenario"], list):  # a mixture: the shipped policies', ...
            assert set(cfg.env["scenario"]) <= set(scenario_names())
            assert path.stem not in scenario_names()  # a scenario's name is its own config
            # trained on the surrogate or in the image loop, evaluated in the image loop
            assert cfg.env["env"]["sensing"] in ("surrogate", "image") and cfg.eval_env is None
            continue
        assert cfg.env["scenario"] == path.stem in scenario_names()
        assert cfg.eval_env_kwargs == cfg.env  # evaluated in the image loop of the same scenario


def test_resolve_train_config_by_algorithm_and_scenario():
    own = resolve_train_config("sac", "moving_target", seed=3)
    assert own.algo == "sac" and own.env["scenario"] == "moving_target" and own.seed == 3
    fallback = resolve_train_config("ppo", "steep")  # no ppo/steep.yaml: the default's settings
    default = resolve_train_config("ppo")
    assert fallback.env["scenario"] == "steep" and fallback.hyperparams == default.hyperparams
    with pytest.raises(ValueError, match="expected one of default"):
        resolve_train_config("ppo", "moving_targte")
    with pytest.raises(ValueError, match="algo='dqn'"):
        resolve_train_config("dqn")


def test_the_evaluation_env_defaults_to_the_image_loop_and_may_differ():
    env = {"scenario": "force", "sensing": "surrogate", "env": {"sensing": "oracle", "dt_s": 0.05}}
    assert image_loop_kwargs(env) == {"scenario": "force", "env": {"dt_s": 0.05}}
    assert env["env"]["sensing"] == "oracle"  # the training env's kwargs are left alone
    cfg = TrainConfig(algo="ppo", total_timesteps=8, env=env, eval_env={"scenario": "hard"})
    assert cfg.eval_env_kwargs == {"scenario": "hard"}


def test_tiny_ppo_trains_saves_loads_and_predicts(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=64, env=SHORT, eval={"freq": 32, "episodes": 2},
                      hyperparams=TINY_PPO)  # fmt: skip
    path = train(cfg, tmp_path, command=["needle-gym", "train", "--test"])
    assert path == tmp_path / "ppo.zip" and path.with_suffix(".json").is_file()
    model, meta = load(path)
    assert meta["algo"] == "ppo" and meta["env"] == {**SHORT, "control_mode": "velocity"}
    # the deterministic action is the policy network's Gaussian mean (clipped to the action
    # space), and it depends on the observation
    import torch

    obs = np.stack([np.zeros(len(OBS_NAMES), np.float32), np.linspace(-5, 5, len(OBS_NAMES),
                                                                       dtype=np.float32)])
    actions = [model.predict(o, deterministic=True)[0] for o in obs]
    assert all(a.shape == (1,) and a.dtype == np.float32 for a in actions)
    with torch.no_grad():
        mean = model.policy.get_distribution(torch.as_tensor(obs)).distribution.mean.numpy()
    np.testing.assert_allclose(np.concatenate(actions), np.clip(mean[:, 0], -1, 1), rtol=1e-5)
    assert actions[0][0] != actions[1][0]
    with pytest.raises(FileNotFoundError, match="no saved policy"):
        load(tmp_path / "missing.zip")
    # beside the model: what made it
    assert meta["steps"] == 64 and meta["seed"] == 0
    assert 0 < meta["eval_time_s"] < meta["wall_time_s"] and meta["steps_per_s"] > 0
    assert meta["command"] == ["needle-gym", "train", "--test"]
    assert meta["config"] == cfg.to_dict() and meta["sensing"] == "image"
    assert meta["git"] == git_state()  # the commit (None outside a git checkout) and dirty flag
    if meta["git"]["commit"] is not None:
        assert len(meta["git"]["commit"]) == 40 and isinstance(meta["git"]["dirty"], bool)
    assert set(meta["versions"]) >= {"needle_gym", "stable_baselines3", "torch"}
    assert load_train_config(tmp_path / "config.yaml") == cfg  # the resolved config, reloadable
    assert "needle-gym train --test" in (tmp_path / "config.yaml").read_text().splitlines()[0]
    # evaluations at 32 and 64 steps, on the same training-range seeds
    rows = json.loads((tmp_path / "evaluations.json").read_text())["rows"]
    assert [r["timesteps"] for r in rows] == [32, 64] and meta["evaluation"] == rows[-1]
    assert (tmp_path / "evaluations.csv").read_text().count("\n") == 3
    # 10 steps at <= 10 mm/s advance the needle <= 5 mm, and every target lies >= 15 mm deep:
    # no episode can succeed, and the Wilson interval of 0 in 2 is [0, 0.658]
    zero_in_two = wilson_interval(0, 2)
    assert zero_in_two == (0.0, pytest.approx(0.6576, abs=1e-4))
    for r in rows:
        assert r["success_rate"] == 0.0 and r["episode_steps_mean"] == 10
        assert (r["success_ci95_low"], r["success_ci95_high"]) == zero_in_two
        assert r["final_error_mm_median"] > 15.0 - 5.0 - 1.0
    best, best_meta = load(tmp_path / "best_model.zip")
    assert best_meta["evaluation"] == meta["best_evaluation"] and best_meta["algo"] == "ppo"
    assert (tmp_path / "training_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "logs" / "progress.csv").is_file()
    # TensorBoard events exactly when tensorboard is installed
    assert meta["tensorboard"] == (importlib.util.find_spec("tensorboard") is not None)
    assert bool(list((tmp_path / "logs").glob("events.out.tfevents*"))) == meta["tensorboard"]
    assert not list(tmp_path.rglob(".*tmp*")) and not list(tmp_path.rglob(".ppo.*"))


def test_a_force_policy_records_its_control_mode_for_the_benchmark(tmp_path):
    from needle_gym.registry import make_agent

    env = {"scenario": "force", "env": SHORT["env"]}
    cfg = TrainConfig(algo="ppo", total_timesteps=32, env=env, eval={"episodes": 1},
                      hyperparams=TINY_PPO)  # fmt: skip
    path = train(cfg, tmp_path)
    assert load(path)[1]["env"]["control_mode"] == "force"  # from the scenario, not the kwargs
    assert hasattr(make_agent(f"sb3:{path}", "force"), "predict")
    with pytest.raises(ValueError, match="control_mode='force'"):
        make_agent(f"sb3:{path}", "velocity")
    mixed = TrainConfig(algo="ppo", total_timesteps=32, env=env, eval_env=SHORT)
    with pytest.raises(ValueError, match="eval_env has control_mode='velocity'"):
        train(mixed, tmp_path / "mixed")



def test_the_wheel_ships_every_training_config():
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    setuptools = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = [Path(p) for p in setuptools["package-data"]["needle_gym.configs"]]
    for path in (root / "configs" / "train").rglob("*.yaml"):
        rel = path.relative_to(root / "configs")
        assert any(len(rel.parts) == len(p.parts) and rel.match(str(p)) for p in patterns), rel
