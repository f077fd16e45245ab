"""Headroom: the rule at its edges, only a test-split run of both agents decides it, and the
kept verdict is what ``--scenarios headroom`` runs (refused once a scenario has changed)."""

from __future__ import annotations

import pytest

from needle_gym.benchmark import headroom as hr
from needle_gym.envs.scenarios import get_scenario


def figures(success: float, plays: str) -> dict:
    return {"success_rate": success, "success_ci95": [success - 0.1, success], "episodes": 100,
            "plays": plays}  # fmt: skip


def results(**scenarios: tuple[float, float]) -> dict:
    return {"split": "test", "records_digest": "abc",
            "scenario_versions": {n: get_scenario(n).version for n in scenarios},
            "scenarios": {n: {"best_classical": figures(b, "pid (classical)"),
                              "upper_bound": figures(u, "pd (classical)")}
                          for n, (b, u) in scenarios.items()}}  # fmt: skip


def test_the_rule_at_its_edges():
    v = hr.headroom_verdict(results(default=(1.0, 1.0), stiff=(0.85, 0.95), force=(0.86, 1.0),
                                    hard=(0.2, 0.94)))  # fmt: skip
    assert v["headroom"] == ["stiff"]
    assert v["retired"] == ["force", "hard"]
    assert v["scenarios"]["stiff"]["best_classical"] == "pid (classical)"


def test_only_a_test_run_of_both_agents_decides():
    tune = {**results(default=(1.0, 1.0)), "split": "tune"}
    with pytest.raises(ValueError, match="test split"):
        hr.headroom_verdict(tune)
    partial = results(default=(1.0, 1.0))
    del partial["scenarios"]["default"]["upper_bound"]
    with pytest.raises(ValueError, match="no upper_bound"):
        hr.headroom_verdict(partial)


def test_the_kept_verdict_is_the_headroom_group(tmp_path, monkeypatch):
    path = tmp_path / "headroom.yaml"
    monkeypatch.setattr(hr, "headroom_path", lambda: path)
    with pytest.raises(ValueError, match="not measured yet"):
        hr.scenario_group("headroom")
    verdict = hr.headroom_verdict(results(default=(1.0, 1.0), stiff=(0.5, 1.0),
                                          hard=(0.6, 0.96)))  # fmt: skip
    hr.write_headroom(verdict, {"command": "needle-gym headroom run", "code_version": "t"})
    assert hr.scenario_group("headroom") == ["default", "stiff", "hard"]
    assert hr.scenario_group("all")[0] == "default"
    verdict["scenario_versions"]["stiff"] += 1  # measured on an older version of the scenario
    hr.write_headroom(verdict, {"command": "needle-gym headroom run", "code_version": "t"})
    with pytest.raises(ValueError, match="measured anew"):
        hr.scenario_group("headroom")
    with pytest.raises(ValueError, match="group"):
        hr.scenario_group("easy")


def test_runs_of_different_scenarios_merge_and_a_scenario_is_measured_once():
    first = hr.headroom_verdict(results(default=(1.0, 1.0), hard=(0.6, 1.0)))
    later = hr.headroom_verdict({**results(stiff=(0.5, 0.99)), "records_digest": "def"})
    merged = hr.merge_verdicts([later, first])
    assert list(merged["scenarios"]) == ["default", "stiff", "hard"]  # the suite's order
    assert merged["headroom"] == ["stiff", "hard"] and merged["retired"] == []
    assert merged["records_digest"] == ["def", "abc"]
    with pytest.raises(ValueError, match="measured once"):
        hr.merge_verdicts([first, hr.headroom_verdict(results(hard=(0.9, 1.0)))])


def test_the_command_takes_several_runs_and_refuses_a_scenario_measured_twice(tmp_path, capsys):
    import json

    from needle_gym.cli import run_command

    runs = []
    for name, figures_ in (("a", {"default": (1.0, 1.0)}), ("b", {"hard": (0.7, 1.0)}),
                           ("c", {"hard": (0.9, 1.0)})):  # fmt: skip
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(results(**figures_)))
        runs.append(str(tmp_path / name))
    assert run_command("headroom", [*runs[:2], "--json"]) == 0
    verdict = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert verdict["headroom"] == ["hard"] and verdict["run_dirs"] == runs[:2]
    assert run_command("headroom", runs) == 2
    assert "measured once" in capsys.readouterr().err
