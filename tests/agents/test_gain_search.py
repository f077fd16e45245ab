"""The classical ladder's gain search: its config checked, its targets the training mixtures,
a unit seeded and reproducible, a stopped run resumed from its journal, and the tuned files
read back as agents that best_classical and upper_bound resolve per scenario."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import yaml

from needle_gym.benchmark.report import merge_overrides, run_benchmark, write_report
from needle_gym.cli import run_command
from needle_gym.config import config_dir, read_yaml
from needle_gym.pages import render
from needle_gym.registry import agent_category, make_agent, resolve_agent
from needle_gym_agents import gain_search
from needle_gym_agents.gain_search import (
    load_tuning_config,
    run_tuning,
    summarize,
    targets_of,
    tune_unit,
    write_tuned,
)

pytest.importorskip("optuna")

TINY = {  # a budget small enough for a test; the shipped config's ranges
    "search": {"trials": 2, "episodes_per_scenario": 1, "block": 1, "sampler_seed": 3},
    "rescore": {"top": 2, "episodes": 1, "block": 2},
    "oracle": {"episodes": 2, "block": 2},
}


@pytest.fixture
def tiny(tmp_path):
    cfg = load_tuning_config()
    cfg.update(copy.deepcopy(TINY))
    cfg["controllers"] = {"pd": cfg["controllers"]["pd"], "pid": cfg["controllers"]["pid"]}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return load_tuning_config(path)


def test_the_config_refuses_unsound_ranges_and_unknown_controllers(tmp_path):
    base = read_yaml(config_dir() / "tuning" / "classical.yaml")
    bad = [
        ("controllers", {"lqr": {"space": {"velocity": {"k": {"low": 0, "high": 1}}}}}, "lqr"),
        ("controllers", {"pd": {"space": {"velocity": {"kp": {"low": 0.0, "high": 1.0,
                                                              "log": True}}}}}, "log"),
        ("controllers", {"dwell": {"space": {"force": {"kp": {"low": 1, "high": 2}}}}}, "force"),
        ("search", {**base["search"], "trials": 0}, "trials"),
    ]  # fmt: skip
    for key, value, match in bad:
        cfg = {**base, key: value}
        path = tmp_path / "bad.yaml"
        path.write_text(yaml.safe_dump(cfg))
        with pytest.raises(ValueError, match=match):
            load_tuning_config(path)


def test_the_mixtures_are_the_ones_the_shipped_policies_train_on():
    targets = {t.name: t for t in targets_of(load_tuning_config())}
    for mode in ("velocity", "force"):
        for algo in ("ppo", "sac", "recurrent_ppo"):
            path = config_dir() / "train" / algo / f"shipped_{mode}.yaml"
            if not path.is_file():  # recurrent PPO trains where a target moves: velocity only
                continue
            train = read_yaml(path)
            assert list(targets[f"mixture_{mode}"].scenarios) == train["env"]["scenario"]
        assert targets[f"mixture_{mode}"].control_mode == mode
    with pytest.raises(ValueError, match="targets"):
        targets_of(load_tuning_config(), ["nowhere"])


def test_a_scenario_file_is_a_target_named_by_its_scenario(tmp_path):
    cfg = load_tuning_config()
    path = str(config_dir() / "scenario_candidates" / "layered.yaml")
    (target,) = targets_of(cfg, [path])
    assert (target.name, target.control_mode, target.scenarios) == ("layered", "force", (path,))
    shadow = tmp_path / "shadow.yaml"
    shadow.write_text(yaml.safe_dump({"name": "stiff", "base": ["default"]}))
    with pytest.raises(ValueError, match="shipped target"):
        targets_of(cfg, [str(shadow)])


def test_a_unit_is_reproducible_and_keeps_the_best_image_loop_candidate(tiny):
    target = targets_of(tiny, ["force"])[0]
    first, again = tune_unit(tiny, target, "pd"), tune_unit(tiny, target, "pd")
    assert first["gains"] == again["gains"] and first["tune_score"] == again["tune_score"]
    assert len(first["candidates"]) == 2
    assert first["tune_score"] == max(c["image"]["score"] for c in first["candidates"])
    space = tiny["controllers"]["pd"]["space"]["force"]
    assert all(space[k]["low"] <= v <= space[k]["high"] for k, v in first["gains"].items())


def test_a_stopped_run_resumes_from_its_journal(tiny, tmp_path, monkeypatch):
    targets = targets_of(tiny, ["force"])
    done = run_tuning(tiny, targets, tmp_path / "run", progress=False)
    assert set(done["force"]) == {"pd", "pid"}
    lines = (tmp_path / "run" / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["result"]["target"] == "force"

    def refuse(*args, **kwargs):
        raise AssertionError("a journaled unit ran again")

    monkeypatch.setattr(gain_search, "tune_unit", refuse)
    assert run_tuning(tiny, targets, tmp_path / "run", progress=False) == done


def test_tuned_files_make_the_agents_best_classical_and_upper_bound_resolve_to(
        tiny, tmp_path, monkeypatch):  # fmt: skip
    targets = targets_of(tiny, ["force"])
    summary = summarize(tiny, targets, run_tuning(tiny, targets, tmp_path / "run",
                                                  progress=False))  # fmt: skip
    stamp = {"command": "needle-gym tune-classical", "code_version": "test"}
    write_tuned(summary, stamp, tmp_path / "tuned")
    monkeypatch.setenv("NEEDLE_GYM_TUNED_DIR", str(tmp_path / "tuned"))
    force = summary["targets"]["force"]
    best, bound = force["best_classical"], force["upper_bound"]
    agent = make_agent(f"tuned:force:{best}", "force")
    assert agent.gains.kp == pytest.approx(force["controllers"][best]["gains"]["kp"])
    assert resolve_agent("best_classical", "force").name == f"tuned:force:{best}"
    oracle = resolve_agent("upper_bound", "force")
    assert oracle.name == f"tuned:force:{bound}" and oracle.env_overrides["env"]["sensing"] == \
        "oracle"  # fmt: skip
    assert agent_category("upper_bound") == "oracle"
    assert agent_category(f"tuned:force:{best}") == "classical"
    with pytest.raises(ValueError, match="tune-classical --targets stiff"):
        resolve_agent("best_classical", "stiff")
    with pytest.raises(ValueError, match="velocity"):
        make_agent("tuned:force:pd", "velocity")

    result = run_benchmark(["force"], ["best_classical", "upper_bound"], episodes=2,
                           backend="serial", progress=False, env_overrides={"env": {
                               "sensing": "surrogate"}})  # fmt: skip
    table = result.table["force"]
    assert table["best_classical"]["plays"] == f"{best} (classical)"
    assert table["upper_bound"]["category"] == "oracle"
    # oracle sensing over the run's surrogate: the needle is found on every frame
    assert table["upper_bound"]["detection_rate_mean"] == 1.0
    assert table["best_classical"]["detection_rate_mean"] < 1.0
    assert "best_classical_vs_upper_bound" not in result.comparisons["force"]
    assert "upper_bound_vs_best_classical" in result.comparisons["force"]
    # the run folder carries the verdict on learning: the upper bound is shown, never counted
    verdict = write_report(result, tmp_path / "bench", plots=False)
    saved = json.loads((tmp_path / "bench" / "results.json").read_text())["verdict"]
    assert saved == json.loads(json.dumps(verdict))
    assert saved["scenarios"]["force"]["agents"]["upper_bound"]["category"] == "oracle"
    assert saved["wins"] == {} and saved["best_algorithm"] is None
    assert "## Verdict" in (tmp_path / "bench" / "report.md").read_text()


def test_an_agents_overrides_win_section_by_section():
    run = {"env": {"sensing": "surrogate", "latency_frames": 2}, "medium": "agar"}
    merged = merge_overrides(run, {"env": {"sensing": "oracle"}})
    assert merged == {"env": {"sensing": "oracle", "latency_frames": 2}, "medium": "agar"}
    assert run["env"]["sensing"] == "surrogate"  # the run's own are untouched


def test_the_command_writes_the_files_and_the_page_and_resumes(tiny, tmp_path, monkeypatch,
                                                              capsys):  # fmt: skip
    config = tmp_path / "config.yaml"
    config.write_text(yaml.safe_dump(tiny))
    page = tmp_path / "docs" / "baselines.md"
    args = ["--config", str(config), "--targets", "force", "--workers", "1", "--no-progress",
            "--tuned-dir", str(tmp_path / "tuned"), "--out", str(tmp_path / "runs")]  # fmt: skip
    assert run_command("tune-classical", [*args, "--markdown", str(page), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["split"] == "tune" and set(out["targets"]) == {"force"}
    assert out["budget"]["trials"] == 2 and out["budget"]["rescore_episodes"] == 1
    tuned = read_yaml(tmp_path / "tuned" / "force.yaml")
    assert tuned["best_classical"] == out["targets"]["force"]["best_classical"]
    assert tuned["stamp"]["command"].startswith("needle-gym tune-classical --config")
    assert page.read_text() == render(page) and "| force | force | pid | classical |" in \
        page.read_text()  # fmt: skip

    # a run of "all" remembers its targets by name: resumed after a scenario joined the suite,
    # it tunes only what it started with
    only_force = tmp_path / "only_force.yaml"
    only_force.write_text(yaml.safe_dump({**tiny, "targets": {"scenarios": "all"}}))
    monkeypatch.setattr(gain_search, "scenario_names", lambda: ("force",))
    capsys.readouterr()
    assert run_command("tune-classical", ["--config", str(only_force), *args[4:], "--json"]) == 0
    run_dir = Path(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["run_dir"])
    assert json.loads((run_dir / "command.json").read_text())["targets"] == "force"

    monkeypatch.setattr(gain_search, "tune_unit", lambda *a, **k: pytest.fail("ran again"))
    again = ["--resume", out["run_dir"], "--targets", "force", "--no-progress",
             "--tuned-dir", str(tmp_path / "again")]  # fmt: skip
    assert run_command("tune-classical", again) == 0
    assert read_yaml(tmp_path / "again" / "force.yaml")["controllers"] == tuned["controllers"]
    assert run_command("tune-classical", ["--config", str(config), "--targets", "nowhere"]) == 2


def test_a_run_of_other_targets_adds_to_the_page_when_the_budget_is_the_same(tmp_path):
    from needle_gym.commands.tune_classical import with_earlier_targets

    cfg = load_tuning_config()
    other = {**cfg, "targets": {"scenarios": ["stiff"]}}
    assert gain_search.budget_hash(other) == gain_search.budget_hash(cfg)
    assert gain_search.config_hash(other) != gain_search.config_hash(cfg)
    data = tmp_path / "tuning.json"
    data.write_text(json.dumps({"result": {"budget_sha256": gain_search.budget_hash(cfg),
                                           "targets": {"force": "earlier", "stiff": "old"}}}))
    now = {"budget_sha256": gain_search.budget_hash(other), "targets": {"stiff": "new"}}
    assert with_earlier_targets(now, data)["targets"] == {"force": "earlier", "stiff": "new"}
    cheaper = {**cfg, "search": {**cfg["search"], "trials": 5}}
    now["budget_sha256"] = gain_search.budget_hash(cheaper)
    assert with_earlier_targets(now, data)["targets"] == {"stiff": "new"}
