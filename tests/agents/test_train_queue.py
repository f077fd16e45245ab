"""The training queue: every seed of every entry trained from its config with its own seed,
shipped under its seed's name with the config that reproduces it and the surrogate it drew
from, and a second run of the queue trains nothing that its journal holds."""

from __future__ import annotations

import json

import pytest
import yaml

from needle_gym.cli import run_command
from needle_gym.envs.surrogate import surrogate_identity
from needle_gym_agents.sb3 import load_train_config
from needle_gym_agents.shipped import shipped_members
from needle_gym_agents.train_queue import item_key, load_queue, run_queue

pytest.importorskip("stable_baselines3")

TINY = {  # 10-step episodes, surrogate sensing: a few seconds a seed
    "algo": "ppo", "total_timesteps": 64, "n_envs": 1, "seed": 0,
    "env": {"medium": "water", "env": {"time_limit_s": 0.5, "sensing": "surrogate"}},
    "eval": {"freq": 64, "episodes": 1}, "checkpoint": {"freq": 64, "keep": 1},
    "hyperparams": {"n_steps": 32, "batch_size": 32, "n_epochs": 1},
}  # fmt: skip


@pytest.fixture
def queue(tmp_path):
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    path = tmp_path / "queue.yaml"
    path.write_text(yaml.safe_dump({"seeds": 2, "seed_stride": 1000, "max_wall_s": 600,
                                    "entries": [{"config": "tiny.yaml",
                                                 "ship": "ppo_velocity"}]}))  # fmt: skip
    return path


def test_a_queue_refuses_a_name_its_config_does_not_train(tmp_path, queue):
    bad = yaml.safe_load(queue.read_text())
    bad["entries"][0]["ship"] = "sac_velocity"
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match="trains ppo in velocity control, not sac_velocity"):
        load_queue(tmp_path / "bad.yaml")
    bad["seed_stride"] = 1
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    with pytest.raises(ValueError, match="seed_stride"):
        load_queue(tmp_path / "bad.yaml")


def test_an_entry_may_have_fewer_seeds_and_the_queue_may_go_seed_by_seed(tmp_path, queue):
    q = yaml.safe_load(queue.read_text())
    (tmp_path / "sac.yaml").write_text(yaml.safe_dump(
        {**TINY, "algo": "sac", "hyperparams": {"learning_starts": 8}}))
    q["entries"].append({"config": "sac.yaml", "ship": "sac_velocity", "seeds": 1})
    (tmp_path / "two.yaml").write_text(yaml.safe_dump(q))
    names = [i.name for i in load_queue(tmp_path / "two.yaml")]
    assert names == ["ppo_velocity_seed0", "ppo_velocity_seed1", "sac_velocity_seed0"]
    (tmp_path / "two.yaml").write_text(yaml.safe_dump({**q, "order": "seed"}))
    names = [i.name for i in load_queue(tmp_path / "two.yaml")]
    assert names == ["ppo_velocity_seed0", "sac_velocity_seed0", "ppo_velocity_seed1"]
    for bad, match in (({**q, "order": "random"}, "order"),
                       ({**q, "entries": [{**q["entries"][0], "seeds": 0}]}, "seeds=0"),
                       ({**q, "entries": [{**q["entries"][0], "seed": 1}]}, "unknown keys")):
        (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(ValueError, match=match):
            load_queue(tmp_path / "bad.yaml")


def test_every_seed_ships_reproducibly_and_the_journal_resumes(tmp_path, queue, monkeypatch):
    models = tmp_path / "models"
    items = load_queue(queue)
    assert [(i.name, i.seed) for i in items] == [("ppo_velocity_seed0", 0),
                                                 ("ppo_velocity_seed1", 1000)]  # fmt: skip
    entries = run_queue(items, tmp_path / "runs", models, log=lambda line: None)
    assert [e["name"] for e in entries] == ["ppo_velocity_seed0", "ppo_velocity_seed1"]
    assert [e["stopped_by"] for e in entries] == ["steps", "steps"]
    monkeypatch.setenv("NEEDLE_GYM_MODELS_DIR", str(models))
    assert shipped_members("ppo", "velocity") == ["ppo:seed0", "ppo:seed1"]
    for item in items:
        meta = json.loads((models / f"{item.name}.json").read_text())
        # the config it claims reproduces it: the file, with the queue's seed and wall-clock guard
        cfg = load_train_config(queue.parent / meta["config_file"], seed=meta["queue"]["seed"],
                                max_wall_s=meta["queue"]["max_wall_s"])  # fmt: skip
        assert meta["config"] == cfg.to_dict() and meta["seed"] == item.seed
        assert meta["surrogate"] == surrogate_identity("default")
    again = run_command("train-queue", ["--queue", str(queue), "--root", str(tmp_path / "runs"),
                                        "--models", str(models), "--list"])  # fmt: skip
    assert again == 0

    def refuse(*args, **kwargs):
        raise AssertionError("a journaled seed trained again")

    monkeypatch.setattr("needle_gym_agents.train_queue.train", refuse)
    assert run_queue(items, tmp_path / "runs", models, log=lambda line: None) == entries
    # the env's reward changes: the journal no longer answers, and the old run is set aside,
    # not resumed
    monkeypatch.setattr("needle_gym_agents.train_queue.REWARD_VERSION", 99)
    with pytest.raises(AssertionError, match="trained again"):
        run_queue(items[:1], tmp_path / "runs", models, log=lambda line: None)
    assert [p.name.split("-")[0] for p in (tmp_path / "runs" / "discarded").iterdir()] \
        == ["ppo_velocity_seed0"]  # fmt: skip
    assert (tmp_path / "runs" / "ppo_velocity_seed0" / "queue_key").read_text().endswith("r99\n")


def test_a_seed_the_wall_clock_guard_stops_says_so(tmp_path, queue):
    q = yaml.safe_load(queue.read_text())
    (tmp_path / "long.yaml").write_text(yaml.safe_dump({**TINY, "total_timesteps": 100_000}))
    q.update(seeds=1, max_wall_s=0.5, entries=[{"config": "long.yaml", "ship": "ppo_velocity"}])
    (tmp_path / "guarded.yaml").write_text(yaml.safe_dump(q))
    [entry] = run_queue(load_queue(tmp_path / "guarded.yaml"), tmp_path / "runs",
                        tmp_path / "models", log=lambda line: None)  # fmt: skip
    assert entry["stopped_by"] == "wall_clock" and entry["steps"] < 100_000
    meta = json.loads((tmp_path / "models" / "ppo_velocity_seed0.json").read_text())
    assert meta["queue"]["stopped_by"] == "wall_clock"


def test_a_seed_is_journaled_by_what_trains_it_not_by_the_files_comments(tmp_path, queue):
    (item, _) = load_queue(queue)
    key = item_key(item)
    config = tmp_path / "tiny.yaml"
    config.write_text("# why these settings\n" + yaml.safe_dump(TINY, default_flow_style=True))
    assert item_key(item) == key
    config.write_text(yaml.safe_dump({**TINY, "total_timesteps": 128}))
    assert item_key(item) != key
