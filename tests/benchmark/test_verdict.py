"""The verdict on learning: what counts as beating the tuned classical ladder, and where it is
written (the results page and the README's headline, from the published data alone)."""

from __future__ import annotations

import json

import pytest

from needle_gym.benchmark.verdict import headline_lines, learning_verdict, outcome
from needle_gym.cli import run_command
from needle_gym.pages import HEADLINE_BEGIN, HEADLINE_END, headline_for


def figures(success: float, category: str = "rl", ci: tuple[float, float] | None = None,
            seeds: int | None = 5) -> dict:  # fmt: skip
    lo, hi = ci if ci is not None else (max(success - 0.1, 0.0), min(success + 0.1, 1.0))
    return {"category": category, "plays": "dwell (rule)" if category == "classical" else None,
            "success_rate": success, "success_ci95": [lo, hi], "training_seeds": seeds}


def poi(low: float, high: float) -> dict:
    return {"probability_of_improvement": (low + high) / 2,
            "probability_of_improvement_ci95": [low, high], "score_iqm": 0.9,
            "reference_score_iqm": 0.7}


def run_of(per_scenario: dict) -> dict:
    """A results.json object: {scenario: {agent: (figures, comparison or None)}}."""
    scenarios = {n: {a: f for a, (f, _) in per.items()} for n, per in per_scenario.items()}
    comparisons = {n: {f"{a}_vs_best_classical": c for a, (_, c) in per.items() if c}
                   for n, per in per_scenario.items()}  # fmt: skip
    agents = list(dict.fromkeys(a for per in per_scenario.values() for a in per))
    return {"agents": agents, "scenarios": scenarios, "comparisons": comparisons}


def test_beating_needs_the_whole_interval_above_a_draw_and_no_lower_success():
    ref = figures(0.8, "classical")
    assert outcome(figures(0.8), ref, poi(0.52, 0.70)) == "beats"
    assert outcome(figures(0.78), ref, poi(0.52, 0.70)) == "no finding"  # scores, not successes
    assert outcome(figures(0.9), ref, poi(0.45, 0.70)) == "no finding"  # the interval holds 0.5
    assert outcome(figures(0.9), ref, poi(0.30, 0.49)) == "loses"
    # a draw on the score, but a success rate whose interval lies below the reference's
    assert outcome(figures(0.4, ci=(0.3, 0.55)), ref, poi(0.4, 0.6)) == "loses"


def test_the_goal_counts_rl_wins_on_headroom_scenarios_only():
    bc = (figures(0.6, "classical"), None)
    win, draw = (figures(0.9), poi(0.6, 0.8)), (figures(0.6), poi(0.4, 0.6))
    imitation_win = (figures(0.95, "imitation"), poi(0.7, 0.9))
    result = run_of({
        "default": {"best_classical": bc, "ppo": win, "sac": draw, "dagger": imitation_win},
        "hard": {"best_classical": bc, "ppo": win, "sac": draw, "dagger": imitation_win},
        "pushed_target": {"best_classical": bc, "ppo": draw, "sac": win, "dagger": imitation_win},
    })
    v = learning_verdict(result, ["hard", "pushed_target"])
    assert v["wins"] == {"ppo": ["hard"], "sac": ["pushed_target"]}  # default is not headroom
    assert "dagger" not in v["wins"]  # imitation is reported, never counted as learning
    assert not v["goal"]["met"]
    assert "does not beat" in headline_lines(v)[0]
    assert any("not a result to quote" in line for line in headline_lines(v))  # no split: not test
    result["scenarios"]["pushed_target"]["ppo"] = win[0]
    result["comparisons"]["pushed_target"]["ppo_vs_best_classical"] = win[1]
    v = learning_verdict(result, ["hard", "pushed_target"])
    assert v["best_algorithm"] == "ppo" and v["goal"]["met"]
    assert headline_lines(v)[0].startswith("**Learning helps here**")


def test_the_best_attempt_is_named_by_its_figures_and_needs_five_seeds():
    bc = (figures(0.8, "classical"), None)
    near, far = (figures(0.75), poi(0.42, 0.6)), (figures(0.5), poi(0.2, 0.4))
    few_seeds_win = (figures(0.95, seeds=3), poi(0.6, 0.8))
    result = run_of({n: {"best_classical": bc, "a_far": far, "b_near": near,
                         "c_few": few_seeds_win} for n in ("hard", "pushed_target")})
    v = learning_verdict(result, ["hard", "pushed_target"])
    # no eligible algorithm wins: the nearer attempt is named, not the first name
    assert v["best_algorithm"] == "b_near" and not v["goal"]["met"]
    assert v["wins"]["c_few"] == ["hard", "pushed_target"] and v["not_eligible"] == {"c_few": 3}
    head = headline_lines(v)[0]
    assert "`b_near`, beats it on 0 of 2: on `hard` it succeeds in 0.75 of the episodes " \
           "against 0.80 (PoI 0.42-0.60)" in head
    assert "`c_few` (3 seeds) shown, not counted" in head


def test_a_run_without_best_classical_gets_no_verdict():
    with pytest.raises(ValueError, match="judges against best_classical"):
        learning_verdict(run_of({"default": {"pd": (figures(1.0, "classical"), None)}}), [])


def test_report_writes_the_verdict_to_the_page_and_the_readme_headline(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    result = run_of({"default": {"best_classical": (figures(0.6, "classical", seeds=None), None),
                                 "ppo": (figures(0.9, seeds=None), poi(0.6, 0.8))}})  # fmt: skip
    result.update(split="test", seed=0, backend="serial", records_digest="ab" * 32)
    for f in result["scenarios"]["default"].values():  # what results_rows reads
        f.update(errors=0, final_error_mm_median=0.4, final_error_mm_ci95=[0.3, 0.5],
                 episodes=30, time_to_target_s_median=5.0, peak_force_n_median=1.0,
                 detection_rate_mean=0.9)
    (run / "results.json").write_text(json.dumps(result))
    readme = tmp_path / "README.md"
    page = tmp_path / "docs" / "results.md"
    readme.write_text("# x\n\nno block\n")
    with pytest.raises(SystemExit):  # refused before the page is published
        run_command("report", [str(run), "--markdown", str(page), "--readme", str(readme)])
    assert "has no headline block" in capsys.readouterr().err and not page.exists()
    readme.write_text(f"# x\n\n{HEADLINE_BEGIN}\nold\n{HEADLINE_END}\n\nafter\n")
    assert run_command("report", [str(run), "--markdown", str(page), "--readme",
                                  str(readme)]) == 0  # fmt: skip
    text = readme.read_text()
    assert text.startswith("# x\n\n") and text.endswith("\n\nafter\n") and "old" not in text
    assert headline_for(page) in text
    assert "beats: 0.90, PoI 0.60-0.80" in text  # default is no headroom scenario here
    assert "## Verdict" in page.read_text() and "not a result to quote" not in text
