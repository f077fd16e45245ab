"""The ``needle-gym`` command line: its subcommands, its exit codes, one run end to end."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from needle_gym.cli import COMMANDS, run_command
from needle_gym.config import LOCALIZER_NAMES

ROOT = Path(__file__).resolve().parents[2]
MINE = ("benchmark", "tracking-study", "simulate", "train")  # the evaluation subcommands


def needle_gym(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "needle_gym", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=300, check=False)  # fmt: skip


def last_json(text: str) -> dict:
    return json.loads(text.strip().splitlines()[-1])


def test_help_lists_every_subcommand():
    proc = needle_gym("--help")
    assert proc.returncode == 0
    listed = [line.split()[0] for line in proc.stdout.split("commands:")[1].strip().splitlines()]
    assert listed == list(COMMANDS)


def test_an_unknown_command_exits_2_with_the_usage():
    proc = needle_gym("bogus")
    assert proc.returncode == 2
    assert "unknown command 'bogus'" in proc.stderr and "benchmark" in proc.stderr
    assert needle_gym().returncode == 2  # no command at all
    with pytest.raises(ValueError, match="unknown command"):
        run_command("bogus")


@pytest.mark.parametrize("name", MINE)
def test_subcommand_help_names_the_program_and_shows_defaults(name, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command(name, ["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: needle-gym {name} ")
    assert "(default: runs)" in out  # every one writes a run folder under --out


def test_benchmark_help_shows_its_defaults(capsys):
    with pytest.raises(SystemExit):
        run_command("benchmark", ["--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--backend {serial,processes,ray}" in out and "(default: processes)" in out
    assert "steps per env per round (default: 400)" in out


def test_robustness_help_names_every_built_in_localizer(capsys):
    with pytest.raises(SystemExit):
        run_command("robustness", ["--help"])
    out = " ".join(capsys.readouterr().out.split())
    for name in LOCALIZER_NAMES:
        assert f"{name}," in out, name


@pytest.mark.parametrize(("name", "args", "message"), [
    ("benchmark", ["--episodes", "0"], "--episodes must be at least 1"),
    ("benchmark", ["--scenarios", "moving_targte"], "expected one of default"),
    ("benchmark", ["--seed", "5000"], "--seed must be in 0..4999 (a block of the tune split)"),
    ("benchmark", ["--split", "validation"], "invalid choice: 'validation'"),
    ("robustness", ["--split", "test", "--seed", "-1"], "--seed must be in 0..4999"),
    ("benchmark", ["--workers", "0"], "--workers must be at least 1"),
    ("tracking-study", ["--runs", "0"], "--runs must be at least 1"),
    ("train", ["--config", "/no/such/train.yaml"], "not found"),
])  # fmt: skip
def test_bad_arguments_exit_2_and_say_why(name, args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command(name, [*args, "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_simulate_writes_plots_and_trajectory_end_to_end(tmp_path):
    proc = needle_gym("simulate", "--out", str(tmp_path), "--speed", "8", "--json")
    assert proc.returncode == 0, proc.stderr
    summary = last_json(proc.stdout)
    run_dir = Path(summary["run_dir"])
    assert run_dir.parent == tmp_path
    for name in ("mesh_snapshots.png", "forces.png", "trajectory.csv"):
        assert (run_dir / name).stat().st_size > 0
        assert f"wrote {run_dir / name}" in proc.stdout
    rows = list(csv.DictReader((run_dir / "trajectory.csv").open()))
    assert len(rows) == summary["steps"]
    depths = [float(r["depth_mm"]) for r in rows]
    # to the target (25 mm along the default axis) and back out
    assert max(depths) > 24.0 and depths[-1] < 1.0
    assert summary["max_depth_mm"] == max(depths)
    assert {r["phase"] for r in rows} == {"insert", "retract"}
    assert not list(run_dir.glob(".*tmp*"))  # no temp files left behind


def test_simulate_rejects_a_bad_speed(tmp_path):
    proc = needle_gym("simulate", "--out", str(tmp_path), "--speed", "-3")
    assert proc.returncode == 2
    assert "--speed must be in (0, " in proc.stderr
    assert not any(tmp_path.iterdir())


def test_benchmark_writes_its_report_and_one_json_line(tmp_path, capsys):
    assert run_command("benchmark", ["--scenarios", "default,latency", "--episodes", "1",
                                     "--backend", "serial", "--out", str(tmp_path),
                                     "--json"]) == 0  # fmt: skip
    result = last_json(capsys.readouterr().out)
    assert list(result["scenarios"]) == ["default", "latency"]
    pd = result["scenarios"]["default"]["pd"]
    for key in ("success_rate", "success_ci95", "final_error_mm_median", "final_error_mm_ci95"):
        assert key in pd
    assert pd["episodes"] == 1 and result["backend"] == "serial"
    assert len(result["records_digest"]) == 64
    run = Path(result["run_dir"])
    for name in ("report.md", "results.json", "records.csv", "success.png", "final_error.png",
                 "tip_error_vs_time.png", "performance_profile.png"):  # fmt: skip
        assert (run / name).stat().st_size > 0, name
    assert json.loads((run / "results.json").read_text())["records_digest"] == \
        result["records_digest"]  # fmt: skip
    assert len((run / "records.csv").read_text().splitlines()) == 1 + 2
    report = (run / "report.md").read_text()
    assert "| default | pd |" in report and "**latency** (v1)" in report


def test_benchmark_compares_agents_and_runs_a_user_controller(tmp_path, capsys):
    assert run_command("benchmark", ["--agents", "pd,tests.toy_agents:HalfSpeed", "--episodes",
                                     "1", "--scenarios", "default", "--backend", "serial",
                                     "--no-plots", "--out", str(tmp_path),
                                     "--json"]) == 0  # fmt: skip
    result = last_json(capsys.readouterr().out)
    toy = result["scenarios"]["default"]["tests.toy_agents:HalfSpeed"]
    assert toy["success_rate"] == 0.0  # it stops 5 mm in, short of the target
    c = result["comparisons"]["default"]["tests.toy_agents:HalfSpeed_vs_pd"]
    assert c["probability_of_improvement"] < 0.5
    assert "tests.toy_agents:HalfSpeed" in (Path(result["run_dir"]) / "report.md").read_text()


def test_benchmark_with_the_oracle_tip_tracks_the_truth(tmp_path, capsys):
    assert run_command("benchmark", ["--episodes", "1", "--scenarios", "default", "--no-plots",
                                     "--backend", "serial", "--tip-sensing", "oracle", "--out",
                                     str(tmp_path), "--json"]) == 0  # fmt: skip
    result = last_json(capsys.readouterr().out)
    assert result["scenarios"]["default"]["pd"]["tracking_rmse_mm_median"] < 0.2


def test_benchmark_with_oracle_sensing_needs_no_frame(tmp_path, capsys):
    assert run_command("benchmark", ["--episodes", "2", "--scenarios", "default", "--no-plots",
                                     "--backend", "serial", "--sensing", "oracle", "--out",
                                     str(tmp_path), "--json"]) == 0  # fmt: skip
    pd = last_json(capsys.readouterr().out)["scenarios"]["default"]["pd"]
    assert pd["detection_rate_mean"] == 1.0 and pd["tracking_rmse_mm_median"] < 0.3


def test_a_stopped_benchmark_resumes_from_its_journal_with_the_same_records(tmp_path, capsys):
    args = ["--scenarios", "default,latency", "--agents", "pd,encoder_only", "--episodes", "2",
            "--sensing", "oracle", "--backend", "serial", "--no-plots", "--out", str(tmp_path),
            "--json"]  # fmt: skip
    assert run_command("benchmark", args) == 0
    whole = last_json(capsys.readouterr().out)
    run = Path(whole["run_dir"])
    journal = (run / "journal.jsonl").read_text().splitlines()
    assert len(journal) == 8 and whole["episodes_resumed"] == 0
    assert json.loads((run / "command.json").read_text())["sensing"] == "oracle"
    # a stop after three episodes, the fourth line cut short by the kill
    (run / "journal.jsonl").write_text("\n".join(journal[:3]) + "\n" + journal[3][:40])
    (run / "results.json").unlink()
    # --resume with another backend: the options (oracle sensing, 2 episodes) come back
    assert run_command("benchmark", ["--resume", str(run), "--backend", "serial", "--no-plots",
                                     "--json"]) == 0  # fmt: skip
    resumed = last_json(capsys.readouterr().out)
    assert resumed["run_dir"] == str(run) and resumed["episodes_resumed"] == 3
    assert resumed["records_digest"] == whole["records_digest"]
    assert resumed["scenarios"] == whole["scenarios"]
    assert len((run / "journal.jsonl").read_text().splitlines()) == 3 + 1 + 5  # the cut line too
    assert json.loads((run / "results.json").read_text())["records_digest"] == \
        whole["records_digest"]  # fmt: skip


def test_benchmark_resume_needs_a_benchmark_s_run_folder(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command("benchmark", ["--resume", str(tmp_path)])
    assert exit_.value.code == 2
    assert "no command.json" in capsys.readouterr().err


def test_fit_surrogate_writes_a_model_that_the_env_loads(tmp_path, capsys):
    assert run_command("fit-surrogate", ["--scenarios", "default", "--episodes", "1", "--out",
                                         str(tmp_path), "--json"]) == 0  # fmt: skip
    result = last_json(capsys.readouterr().out)
    run = Path(result["run_dir"])
    assert result["frames"] > 20 and (run / "surrogate_fit.png").stat().st_size > 0
    assert "in_plane_detection_rate" in result["summary"]
    import gymnasium as gym

    env = gym.make("NeedleInsert-v0", env={"sensing": "surrogate",
                                           "surrogate_model": str(run / "surrogate.yaml")})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_benchmark_speed_of_a_fast_sensing_against_the_image_loop(capsys):
    assert run_command("benchmark", ["--speed", "--sensing", "oracle", "--speed-rounds", "1",
                                     "--json"]) == 0  # fmt: skip
    result = last_json(capsys.readouterr().out)
    assert result["steps_per_s"] > result["steps_per_s_image"] > 0 and result["ratio"] > 1


def test_benchmark_lists_its_scenarios(capsys):
    assert run_command("benchmark", ["--list-scenarios", "--json"]) == 0
    out = capsys.readouterr().out
    listed = last_json(out)["scenarios"]
    assert "moving_target" in listed and listed["force"]["control_mode"] == "force"
    assert "Respiration" in out


def test_sweep_constant_prints_a_rate_per_constant_and_medium(capsys):
    assert run_command("sweep-constant", ["--constants", "0.3", "1.0", "--media", "water",
                                          "--episodes", "2", "--workers", "1", "--json"]) == 0
    result = last_json(capsys.readouterr().out)
    assert list(result["success_rate"]) == ["0.3", "1"]
    assert set(result["success_rate"]["0.3"]) == {"water", "overall"}
    # 3 mm/s passes through the zone without stopping, full speed overshoots: neither succeeds
    assert result["success_rate"]["0.3"]["water"] == 0.0
    assert result["success_rate"]["1"]["water"] == 0.0


def test_tracking_study_tunes_and_writes_its_outputs(tmp_path, capsys):
    argv = ["--protocol", "grid", "--runs", "1", "--out", str(tmp_path), "--json"]
    assert run_command("tracking-study", argv) == 0
    summary = last_json(capsys.readouterr().out)
    run_dir = Path(summary["run_dir"])
    assert (run_dir / "tracking_grid.png").stat().st_size > 0
    tuned = yaml.safe_load((run_dir / "tracker_tuned.yaml").read_text())
    assert tuned == {"tracker": {"process_accel_mm_s2": summary["best_process_accel_mm_s2"],
                                 "measurement_std_mm": summary["best_measurement_std_mm"]}}
    study = json.loads((run_dir / "study.json").read_text())
    assert study == {k: v for k, v in summary.items() if k != "run_dir"}
    assert summary["frames"] > 50 and summary["runs"] == 1


@pytest.mark.parametrize("script", ["benchmark.py", "tracking_study.py",
                                    "simulate_insertion.py", "train.py"])  # fmt: skip
def test_scripts_are_wrappers_over_the_subcommands(script, tmp_path):
    """``make run`` calls scripts/benchmark.py: run from any folder, it finds the checkout."""
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / script), "--help"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=60)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: needle-gym ")


@pytest.mark.parametrize(("agent", "reason"), [
    ("sb3:/no/such/policy.zip", "cannot be built for velocity control"),
    ("tests.toy_agents:NoSuchAgent", "could not be loaded"),
    ("no_such_plugin_module:Agent", "No module named 'no_such_plugin_module'"),
])  # fmt: skip
def test_an_agent_that_cannot_be_built_stops_the_benchmark_before_any_episode(
        agent, reason, tmp_path, capsys):  # fmt: skip
    with pytest.raises(SystemExit) as exit_:
        run_command("benchmark", ["--agents", f"pd,{agent}", "--scenarios", "default",
                                  "--episodes", "1", "--backend", "serial", "--sensing", "oracle",
                                  "--out", str(tmp_path)])  # fmt: skip
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"agent '{agent}'" in err and reason in err
    assert not any(tmp_path.iterdir())  # stopped before the run folder: nothing half-written


def test_a_benchmark_whose_episodes_raise_exits_non_zero(tmp_path, capsys):
    code = run_command("benchmark", ["--agents", "tests.toy_agents:RaisesOnDeepTip", "--scenarios",
                                     "default", "--episodes", "1", "--backend", "serial",
                                     "--sensing", "oracle", "--no-plots", "--out", str(tmp_path),
                                     "--json"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 1 and "1 episodes raised" in captured.err and "controller bug" in captured.err
    assert last_json(captured.out)["errors"][0]["error"] == "RuntimeError: controller bug"
