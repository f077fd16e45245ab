"""A learned algorithm shipped with several training seeds: a benchmark of ``ppo`` runs every
seed on every episode, its figures pool them with intervals bootstrapped over seeds then
episodes, and its comparison with the reference pairs each episode with the reference's."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from needle_gym.benchmark.report import run_benchmark
from needle_gym.benchmark.statistics import (
    hierarchical_bootstrap_ci,
    mean_paired_improvement,
    paired_improvement,
)
from needle_gym.registry import agent_category, agent_members, make_agent
from needle_gym_agents.shipped import models_dir, ship, shipped_members

pytest.importorskip("stable_baselines3")


def test_the_interval_holds_the_spread_between_seeds():
    # two seeds that disagree completely: an episode bootstrap of the pooled scores would be
    # narrow around 0.5; resampling the seeds first reaches both ends
    point, low, high = hierarchical_bootstrap_ci([np.zeros(30), np.ones(30)], seed=1)
    assert point == 0.5 and low == 0.0 and high == 1.0
    same = hierarchical_bootstrap_ci([np.full(30, 0.7), np.full(30, 0.7)], seed=1)
    assert same == pytest.approx((0.7, 0.7, 0.7))
    with pytest.raises(ValueError, match="empty"):
        hierarchical_bootstrap_ci([np.array([])])


def test_paired_improvement_counts_wins_and_half_ties_per_episode():
    pairs = np.array([[1.0, 0.5], [0.2, 0.2], [0.1, 0.9], [0.8, 0.3]])
    assert paired_improvement(pairs) == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    assert mean_paired_improvement([pairs, pairs[:1]]) == pytest.approx((2.5 / 4 + 1.0) / 2)
    with pytest.raises(ValueError, match="n, 2"):
        paired_improvement(np.ones(4))


@pytest.fixture
def two_seeds(tmp_path, monkeypatch):
    """ppo in velocity control shipped as two training seeds (copies of the one policy)."""
    for k in (0, 1):
        ship(models_dir() / "ppo_velocity_seed0.zip", f"ppo_velocity_seed{k}", tmp_path)
    monkeypatch.setenv("NEEDLE_GYM_MODELS_DIR", str(tmp_path))
    return tmp_path


def test_an_algorithm_stands_for_its_shipped_seeds(two_seeds):
    assert shipped_members("ppo", "velocity") == ["ppo:seed0", "ppo:seed1"]
    assert agent_members("ppo", "velocity") == ["ppo:seed0", "ppo:seed1"]
    assert agent_members("ppo:seed1", "velocity") == ["ppo:seed1"]
    assert agent_members("pd", "velocity") == ["pd"]
    make_agent("ppo:seed1", "velocity")
    with pytest.raises(ValueError, match="2 training seeds.*ppo:seed0"):
        make_agent("ppo", "velocity")
    with pytest.raises(ValueError, match="ship name"):
        ship(two_seeds / "ppo_velocity_seed0.zip", "ppo_velocity_s2", two_seeds)
    shutil.rmtree(two_seeds)
    two_seeds.mkdir()
    assert shipped_members("ppo", "velocity") is None


def test_a_kind_whose_name_holds_an_underscore_keeps_its_seeds_apart(tmp_path, monkeypatch):
    from needle_gym_agents.shipped import shipped_modes, split_name

    for stem in ("ppo_velocity_seed0", "recurrent_ppo_velocity_seed0",
                 "recurrent_ppo_velocity_seed3"):  # fmt: skip
        (tmp_path / f"{stem}.zip").write_bytes(b"")
    monkeypatch.setenv("NEEDLE_GYM_MODELS_DIR", str(tmp_path))
    assert split_name("recurrent_ppo_velocity") == ("recurrent_ppo", "velocity")
    assert shipped_members("recurrent_ppo", "velocity") == ["recurrent_ppo:seed0",
                                                            "recurrent_ppo:seed3"]  # fmt: skip
    assert shipped_members("ppo", "velocity") == ["ppo:seed0"]
    assert shipped_modes("recurrent_ppo") == ("velocity",)
    assert agent_category("recurrent_ppo") == "rl"


def test_a_benchmark_runs_every_seed_and_pools_them(two_seeds):
    oracle = {"env": {"sensing": "oracle"}}
    result = run_benchmark(["default"], ["pd", "ppo"], episodes=3, backend="serial",
                           progress=False, env_overrides=oracle)  # fmt: skip
    assert {r.agent for r in result.records} == {"pd", "ppo:seed0", "ppo:seed1"}
    ppo = result.table["default"]["ppo"]
    assert ppo["training_seeds"] == 2 and ppo["episodes"] == 6
    assert set(ppo["seeds"]) == {"seed0", "seed1"}
    # the copies are one policy: the seeds' records and figures agree
    assert ppo["seeds"]["seed0"] == ppo["seeds"]["seed1"]
    assert ppo["category"] == "rl"
    low, high = ppo["score_iqm_ci95"]
    assert low <= ppo["score_iqm"] <= high
    c = result.comparisons["default"]["ppo_vs_pd"]
    assert c["paired_episodes"] == 6 and c["training_seeds"] == 2
    assert "pd" in result.table["default"] and "training_seeds" not in result.table["default"]["pd"]
