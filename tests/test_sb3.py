"""SB3 policies: config validation, a tiny training run, save/load, and the benchmark's loader."""

from __future__ import annotations

import numpy as np
import pytest

from agents.sb3 import TrainConfig, load, load_train_config, train
from needle_gym.envs.observation import OBS_NAMES


def test_train_config_rejects_bad_values(tmp_path):
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn", total_timesteps=10)
    with pytest.raises(ValueError, match="total_timesteps"):
        TrainConfig(algo="ppo", total_timesteps=0)
    with pytest.raises(ValueError, match="training seeds"):  # evaluation seeds are the benchmark's
        TrainConfig(algo="ppo", total_timesteps=10, seed=1_000_000_000)
    path = tmp_path / "t.yaml"
    path.write_text("algo: ppo\ntotal_timesteps: 10\nlearning_rate: 0.1\n")
    with pytest.raises(ValueError, match="unknown key 'learning_rate'"):
        load_train_config(path)


def test_shipped_train_configs_load():
    for name in ("ppo", "sac"):
        cfg = load_train_config(f"configs/train/{name}.yaml", total_timesteps=5)
        assert cfg.algo == name and cfg.total_timesteps == 5


def test_tiny_ppo_trains_saves_loads_and_predicts(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=64, env={"medium": "water"},
                      hyperparams={"n_steps": 32, "batch_size": 32, "n_epochs": 1})  # fmt: skip
    path = train(cfg, tmp_path)
    assert path.is_file() and path.with_suffix(".json").is_file()
    model, meta = load(path)
    assert meta["algo"] == "ppo" and meta["env"] == {"medium": "water"}
    action, _ = model.predict(np.zeros(len(OBS_NAMES), np.float32), deterministic=True)
    assert action.shape == (1,) and -1.0 <= float(action[0]) <= 1.0
    with pytest.raises(FileNotFoundError, match="no saved policy"):
        load(tmp_path / "missing.zip")
