"""Every shipped policy can be trained again from the config that claims it, at this code: its
recorded config is that file's (with the queue's seed and wall-clock guard), it trained on the
env's reward as it is now, and the surrogate it trained on still loads with the version and file
hash it recorded."""

from __future__ import annotations

import json

import pytest

from needle_gym.config import config_dir
from needle_gym.envs.surrogate import surrogate_identity
from needle_gym.envs.task import REWARD_VERSION
from needle_gym_agents.sb3 import TrainConfig, load_train_config
from needle_gym_agents.shipped import models_dir, shipped_names

pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("name", shipped_names())
def test_the_shipped_policy_is_its_configs(name):
    meta = json.loads((models_dir() / f"{name}.json").read_text())
    assert "config_file" in meta, (f"{name} names no config that reproduces it: ship policies "
                                   "through the training queue (needle-gym train-queue)")
    queue = meta["queue"]
    cfg = load_train_config(config_dir() / meta["config_file"], seed=queue["seed"],
                            max_wall_s=queue["max_wall_s"])  # fmt: skip
    # the recorded config as this code reads it (a key added since takes its default)
    assert TrainConfig(**meta["config"]).to_dict() == cfg.to_dict()
    assert meta.get("reward_version") == REWARD_VERSION, (
        f"{name} trained on reward version {meta.get('reward_version', 1)}, the env's is "
        f"{REWARD_VERSION}: train it again (needle-gym train-queue)")
    if meta.get("surrogate") is not None:
        assert surrogate_identity(meta["surrogate"]["model"]) == meta["surrogate"]
