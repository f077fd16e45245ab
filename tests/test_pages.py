"""The docs pages: a command publishes its result as stamped data, the page is rebuilt from it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from needle_gym.cli import run_command
from needle_gym.io import current_command, running
from needle_gym.pages import publish, render, run_stamp, stamp_run
from needle_gym.validation.coupled import LIMITS


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_a_page_without_data_says_what_would_measure_it(tmp_path):
    text = render(tmp_path / "validation.md")
    assert "Not measured yet: `needle-gym validate-physics --markdown docs/validation.md`" in text
    assert "No benchmark run is published yet" in render(tmp_path / "results.md")


def test_publish_stamps_the_data_and_rebuilds_the_page_from_it(tmp_path):
    page = tmp_path / "validation.md"
    result = {k: 0.5 for k in LIMITS}
    publish(page, "validate_physics", result, ["needle-gym", "validate-physics", "--x"])
    data = json.loads((tmp_path / "data" / "validate_physics.json").read_text())
    assert data["result"] == result
    assert data["stamp"]["command"] == "needle-gym validate-physics --x"
    assert data["stamp"]["code_version"] and "cores" in data["stamp"]["machine"]
    text = page.read_text()
    assert text == render(page)  # the page is a function of its data alone
    assert "`needle-gym validate-physics --x`" in text and data["stamp"]["code_version"] in text
    first = next(k for k in LIMITS if LIMITS[k][0] != "info")
    assert f"| {first} | 0.5 |" in text
    # a second data file of the same page keeps the first one's section
    publish(page, "validate_ultrasound", {"speckle_snr": 1.9}, ["needle-gym", "u"])
    assert "| speckle_snr | 1.9 |" in page.read_text() and f"| {first} | 0.5 |" in page.read_text()


def test_a_page_published_inside_a_command_names_the_whole_command(tmp_path, monkeypatch):
    # started as scripts/validate_physics.py, the process's own argv lacks the command's name
    monkeypatch.setattr("sys.argv", ["scripts/validate_physics.py", "--markdown", "x"])
    page = tmp_path / "validation.md"
    with running(["needle-gym", "validate-physics", "--markdown", "x"]):
        publish(page, "validate_physics", {k: 0.5 for k in LIMITS})
    data = json.loads((tmp_path / "data" / "validate_physics.json").read_text())
    assert data["stamp"]["command"] == "needle-gym validate-physics --markdown x"
    assert current_command() == ["needle-gym", "--markdown", "x"]  # outside: the process's


def test_every_command_runs_inside_its_own_command_line(monkeypatch):
    import needle_gym.commands.report as report

    seen = []
    monkeypatch.setattr(report, "main", lambda argv, prog: seen.append(current_command()) or 0)
    assert run_command("report", ["runs/x", "--json"]) == 0
    assert seen == [["needle-gym", "report", "runs/x", "--json"]]


def test_publish_refuses_an_unknown_page_or_data_name(tmp_path):
    with pytest.raises(ValueError, match="the pages and their data are results.md"):
        publish(tmp_path / "validation.md", "results", {})
    with pytest.raises(ValueError, match="no such page"):
        render(tmp_path / "notes.md")
    assert not (tmp_path / "data").exists()  # nothing half-written


def test_report_publishes_a_benchmark_run(tmp_path, capsys):
    assert run_command("benchmark", ["--scenarios", "default", "--episodes", "2", "--backend",
                                     "serial", "--sensing", "oracle", "--no-plots", "--out",
                                     str(tmp_path / "runs"), "--json"]) == 0  # fmt: skip
    run = last_json(capsys.readouterr().out)
    # a run made at another code version (a worktree, an older checkout) is published as such
    started = json.loads((Path(run["run_dir"]) / "stamp.json").read_text())
    assert started["command"].startswith("needle-gym benchmark --scenarios default")
    (Path(run["run_dir"]) / "stamp.json").write_text(json.dumps({**started,
                                                                 "code_version": "abc1234"}))
    page = tmp_path / "docs" / "results.md"
    assert run_command("report", [run["run_dir"], "--markdown", str(page), "--json"]) == 0
    out = last_json(capsys.readouterr().out)
    assert out["records_digest"] == run["records_digest"]
    text = page.read_text()
    assert text == render(page) and run["records_digest"][:16] in text
    stamp = json.loads((page.parent / "data" / "results.json").read_text())["stamp"]
    assert stamp["command"].startswith("needle-gym benchmark --scenarios default --agents pd")
    assert stamp["code_version"] == "abc1234" and "code version `abc1234`" in text
    rate = run["scenarios"]["default"]["pd"]["success_rate"]
    assert f"| default | pd | classical | {rate:.2f} [" in text


def test_a_run_resumed_at_another_code_version_names_both(tmp_path, monkeypatch):
    import needle_gym.pages as pages

    monkeypatch.setattr(pages, "code_version", lambda: "aaa")
    assert stamp_run(tmp_path, ["needle-gym", "benchmark"])["code_version"] == "aaa"
    assert stamp_run(tmp_path, ["needle-gym", "benchmark"])["code_version"] == "aaa"
    monkeypatch.setattr(pages, "code_version", lambda: "bbb")
    assert stamp_run(tmp_path, ["needle-gym", "benchmark"])["code_version"] == "aaa, resumed at bbb"
    assert run_stamp(tmp_path)["code_version"] == "aaa, resumed at bbb"
    assert run_stamp(tmp_path / "none") is None
    # a run from before runs kept a stamp, resumed: its start is not made up
    (tmp_path / "old").mkdir()
    assert stamp_run(tmp_path / "old", ["needle-gym", "benchmark"], resumed=True) is None
    assert run_stamp(tmp_path / "old") is None


def test_report_says_what_is_wrong_with_a_folder_that_is_no_run(tmp_path, capsys):
    with pytest.raises(SystemExit):
        run_command("report", [str(tmp_path)])
    assert "results.json is missing" in capsys.readouterr().err
    (tmp_path / "results.json").write_text('{"not": "a benchmark"}')
    with pytest.raises(SystemExit):
        run_command("report", [str(tmp_path)])
    assert "is no benchmark's results.json" in capsys.readouterr().err


def test_report_refuses_an_unknown_page_before_reading_the_run(tmp_path, capsys):
    with pytest.raises(SystemExit):  # the run folder is not even read: the page is wrong first
        run_command("report", [str(tmp_path), "--markdown", str(tmp_path / "notes.md")])
    assert "the pages and their data are results.md" in capsys.readouterr().err
    assert not (tmp_path / "data").exists()



def test_the_code_version_is_dirty_for_code_changes_not_for_docs(tmp_path):
    import subprocess

    from needle_gym.pages import code_version

    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "needle_gym").mkdir()
    (tmp_path / "needle_gym" / "a.py").write_text("x = 1\n")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "page.md").write_text("old\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    clean = code_version(tmp_path)
    (tmp_path / "docs" / "page.md").write_text("a measurement wrote this\n")
    assert code_version(tmp_path) == clean and not clean.endswith("-dirty")
    (tmp_path / "needle_gym" / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == clean + "-dirty"


def test_the_learned_localizer_page_compares_worst_media_and_says_what_is_missing(tmp_path):
    page = tmp_path / "learned_localizer.md"
    text = render(page)
    assert "Not measured yet (`frames_scanner_look`)" in text and "robustness --axes" in text
    media = {"water": {"detection_rate": 1.0, "false_positive_rate": 0.0, "tip_median_mm": 0.1,
                       "angle_mae_deg": 0.2},
             "agar": {"detection_rate": 0.9, "false_positive_rate": 0.05, "tip_median_mm": 0.3,
                      "angle_mae_deg": 0.7}}  # fmt: skip
    look = {"scanner_look": {**media, "fast": media, "cnn": {"water": media["water"]}},
            "scanner_look_ms_per_frame_fast": 3.5, "scanner_look_ms_per_frame_cnn": 2.25,
            "timing": "the fastest of 3"}
    publish(page, "frames_scanner_look", look, ["needle-gym", "evaluate-localizer", "--x"])
    publish(page, "short_cnn", {"detection_by_visible_length": {
        "at_least_2mm": {"detection_rate": 0.97, "frames": 10, "detected": 9},
        "bands": [{"detection_rate": 0.1}, {"detection_rate": 0.95}]}}, ["needle-gym", "t"])
    text = page.read_text()
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines()}
    # worst medium: the lowest detection, the highest error; fast's figures, then the CNN's
    assert "| 0.900 | 1.000 |" in rows["scanner look: detection rate (worst medium)"]
    assert "| 0.300 | 0.100 |" in rows["scanner look: tip median mm (worst medium)"]
    assert "| 3.5 | 2.2 |" in rows["scanner look: ms a frame (the fastest of 3)"]
    assert rows["short needles: frames with >= 2 mm of shaft detected"].endswith("| - | 0.97 |")
    assert rows["short needles: 2-5 mm of shaft detected"].endswith("| - | 0.95 |")
    # the Gabor localizer's short-line option beside its default, far-off detections said
    publish(page, "short_gabor", {"detection_by_visible_length": {
        "at_least_2mm": {"detection_rate": 0.91}, "bands": [{}, {"detection_rate": 0.05}]}},
        ["needle-gym", "t"])  # fmt: skip
    publish(page, "short_gabor_entry", {"detection_by_visible_length": {
        "at_least_2mm": {"detection_rate": 0.99, "off_by_2mm": 0},
        "bands": [{}, {"detection_rate": 0.93, "off_by_2mm": 3}]}}, ["needle-gym", "t"])
    rows = {line.split(" | ")[0].lstrip("| "): line for line in page.read_text().splitlines()}
    assert rows["short needles: 2-5 mm of shaft detected"].endswith(
        "| 0.05; 0.93 (3 > 2 mm off) with `entry_min_length_mm` | 0.95 |")
    assert "| 0.91; 0.99 with `entry_min_length_mm` |" in rows[
        "short needles: frames with >= 2 mm of shaft detected"]
    assert "`needle-gym evaluate-localizer --x`" in text
    assert "Not measured yet (`frames_plain`)" in text
    # the CNN timed on torch and on onnxruntime: both shown
    publish(page, "frames_plain", {"by_medium": media, "ms_per_frame_fast": 5.3,
                                   "ms_per_frame_cnn": 6.9, "ms_per_frame_cnn_onnx": 3.66},
            ["needle-gym", "evaluate-localizer", "--y"])  # fmt: skip
    plain = "| plain frames: ms a frame (the mean of the accuracy pass"  # no timing said: old data
    row = next(line for line in page.read_text().splitlines() if line.startswith(plain))
    assert row.endswith("| 5.3 | 6.9 (torch), 3.7 (onnxruntime) |")


def test_commands_publish_to_the_learned_localizer_page_or_refuse_before_any_work(
        tmp_path, capsys):  # fmt: skip
    page = tmp_path / "learned_localizer.md"
    assert run_command("evaluate-localizer", ["--n", "6", "--localizers", "fast", "--sequences",
                                              "0", "--scanner-look", "--markdown",
                                              str(page)]) == 0  # fmt: skip
    assert (tmp_path / "data" / "frames_scanner_look.json").is_file()
    assert "Not measured yet (`frames_scanner_look`)" not in page.read_text()
    with pytest.raises(SystemExit):  # the reproduction page takes no scanner-look run
        run_command("evaluate-localizer", ["--n", "6", "--scanner-look", "--markdown",
                                           str(tmp_path / "reproduction.md")])  # fmt: skip
    assert "docs/learned_localizer.md" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run_command("robustness", ["--markdown", str(tmp_path / "results.md")])
    assert "with data 'robustness'" in capsys.readouterr().err
    frame = tmp_path / "f.png"
    frame.write_bytes(b"")
    assert run_command("localize", [str(frame), "--markdown", str(page)]) == 2
    assert "give --ground-truth" in capsys.readouterr().err
    # the tracking study publishes a localizer's defaults or the Gabor short-line option only
    for settings in (["entry_tolerance_mm=3"], ["entry_min_length_mm=2", "min_length_mm=4"]):
        sets = [v for s in settings for v in ("--localizer-set", s)]
        with pytest.raises(SystemExit):
            run_command("tracking-study", ["--sensing", "image", *sets, "--markdown", str(page)])
        assert "only --localizer-set entry_min_length_mm" in capsys.readouterr().err
