"""Two benchmark runs compared figure by figure: intervals, agreement, labels, bad folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from needle_gym.benchmark.comparison import (
    compare_runs,
    intervals_overlap,
    load_run,
    merged_table,
)
from needle_gym.cli import run_command


def figures(success: float, success_ci: list[float], error: float, error_ci: list[float]) -> dict:
    return {"success_rate": success, "success_ci95": success_ci,
            "final_error_mm_median": error, "final_error_mm_ci95": error_ci}  # fmt: skip


def write_run(folder: Path, table: dict, sensing: str | None = None, seed: int = 0) -> Path:
    folder.mkdir(parents=True)
    results = {"scenarios": table, "seed": seed, "split": "tune",
               "episodes": {s: 100 for s in table}, "records_digest": folder.name}  # fmt: skip
    (folder / "results.json").write_text(json.dumps(results))
    if sensing is not None:  # else no command.json: the run is labelled by its folder
        (folder / "command.json").write_text(json.dumps({"sensing": sensing}))
    return folder


@pytest.fixture
def two_runs(tmp_path):
    image = write_run(tmp_path / "image", {
        "default": {"pd": figures(1.0, [0.96, 1.0], 0.39, [0.34, 0.48]),
                    "ppo": figures(1.0, [0.96, 1.0], 0.40, [0.35, 0.45])},
        "stiff": {"pd": figures(0.11, [0.06, 0.19], 1.18, [1.16, 1.19])},
    }, sensing="image")  # fmt: skip
    surrogate = write_run(tmp_path / "surrogate", {
        "default": {"pd": figures(1.0, [0.96, 1.0], 0.27, [0.24, 0.33])},
        "stiff": {"pd": figures(0.82, [0.73, 0.88], 1.12, [1.08, 1.17])},
    }, sensing="surrogate")  # fmt: skip
    return image, surrogate


@pytest.mark.parametrize(("a", "b", "overlap"), [
    ([0.0, 1.0], [0.5, 2.0], True),
    ([0.0, 1.0], [1.0, 2.0], True),  # touching ends share a point
    ([0.0, 0.99], [1.0, 2.0], False),
    ([1.0, 2.0], [0.0, 0.5], False),
    (None, [0.0, 1.0], None),
    ([None, None], [0.0, 1.0], None),
])  # fmt: skip
def test_intervals_overlap_when_they_share_a_point(a, b, overlap):
    assert intervals_overlap(a, b) is overlap


def test_each_figure_agrees_only_where_its_intervals_overlap(two_runs):
    result = compare_runs(load_run(two_runs[0]), load_run(two_runs[1]))
    assert result["labels"] == ["image", "surrogate"]  # from each run's --sensing
    default, stiff = result["pairs"]["default"]["pd"], result["pairs"]["stiff"]["pd"]
    assert default["success_agree"] and not default["final_error_agree"]  # 0.34 > 0.33
    assert not stiff["success_agree"] and stiff["final_error_agree"]
    assert stiff["success_gap"] == pytest.approx(0.82 - 0.11)
    assert result["agree"] == {"success": {"agree": 1, "of": 2},
                               "final_error": {"agree": 1, "of": 2}}  # fmt: skip
    # ppo ran only in the first: left out of the pairs, and listed
    assert "ppo" not in result["pairs"]["default"]
    assert result["only_in_first"] == ["default/ppo"] and result["only_in_second"] == []
    assert result["same_episodes"]


def test_runs_of_different_seeds_are_compared_and_flagged(tmp_path, two_runs):
    other = write_run(tmp_path / "other_seed", {
        "default": {"pd": figures(1.0, [0.96, 1.0], 0.39, [0.34, 0.48])}}, seed=7)
    result = compare_runs(load_run(two_runs[0]), load_run(other))
    assert not result["same_episodes"] and result["settings_that_differ"] == ["seed"]
    assert result["labels"][1] == "other_seed"  # no command.json: the folder's name


def test_the_merged_table_names_each_run_s_agent(two_runs):
    first, second = load_run(two_runs[0]), load_run(two_runs[1])
    table = merged_table(compare_runs(first, second), first, second)
    assert list(table["stiff"]) == ["pd (image)", "pd (surrogate)"]
    assert table["stiff"]["pd (surrogate)"]["success_rate"] == 0.82


def test_a_folder_without_results_or_with_other_results_is_refused(tmp_path):
    (tmp_path / "running").mkdir()
    with pytest.raises(FileNotFoundError, match="no results.json.*--resume"):
        load_run(tmp_path / "running")
    (tmp_path / "running" / "results.json").write_text(json.dumps({"frames": 3}))
    with pytest.raises(ValueError, match="not a benchmark's results"):
        load_run(tmp_path / "running")


def test_the_command_prints_the_table_the_counts_and_one_json_line(two_runs, tmp_path, capsys):
    plot = tmp_path / "figures" / "gap.png"  # its folder is made
    assert run_command("compare-runs", [str(two_runs[0]), str(two_runs[1]), "--plot", str(plot),
                                        "--json"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "0.82 [0.73, 0.88]" in out and "success: the 95 % intervals overlap in 1 of 2" in out
    assert json.loads(out.strip().splitlines()[-1])["agree"]["success"] == {"agree": 1, "of": 2}
    assert plot.stat().st_size > 0


def test_the_command_tells_runs_of_the_same_sensing_apart_by_folder(tmp_path, capsys):
    table = {"default": {"pd": figures(1.0, [0.96, 1.0], 0.39, [0.34, 0.48])}}
    a, b = write_run(tmp_path / "a", table, "image"), write_run(tmp_path / "b", table, "image")
    assert run_command("compare-runs", [str(a), str(b), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["labels"] == ["a", "b"]


@pytest.mark.parametrize(("args", "message"), [
    (["--labels", "only_one"], "give two names"),
    (["--labels", "a,"], "give two names"),
])  # fmt: skip
def test_bad_labels_exit_2_and_say_why(args, message, two_runs, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command("compare-runs", [str(two_runs[0]), str(two_runs[1]), *args])
    assert exit_.value.code == 2 and message in capsys.readouterr().err


def test_a_missing_run_folder_exits_2_and_says_why(tmp_path, two_runs, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command("compare-runs", [str(two_runs[0]), str(tmp_path / "nowhere")])
    assert exit_.value.code == 2 and "no results.json" in capsys.readouterr().err


def test_different_episode_counts_in_a_shared_scenario_are_flagged(tmp_path, two_runs):
    other = write_run(tmp_path / "fewer", {
        "stiff": {"pd": figures(0.1, [0.02, 0.4], 1.1, [1.0, 1.2])}}, "image")
    results = json.loads((other / "results.json").read_text())
    (other / "results.json").write_text(json.dumps({**results, "episodes": {"stiff": 10}}))
    result = compare_runs(load_run(two_runs[1]), load_run(other))
    assert result["settings_that_differ"] == ["episodes"]


def test_a_run_of_each_scenario_s_own_sensing_is_labelled_own(tmp_path):
    table = {"default": {"pd": figures(1.0, [0.96, 1.0], 0.39, [0.34, 0.48])}}
    run = write_run(tmp_path / "full", table)
    (run / "command.json").write_text(json.dumps({"sensing": None, "agents": "pd"}))
    assert load_run(run).label == "own"
