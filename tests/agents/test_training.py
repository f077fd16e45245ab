"""Training runs: the progress display, same seed same policy, checkpoints and resume, the
evaluation log, and the ``needle-gym train`` command line."""

from __future__ import annotations

import io
import json

import pytest
import torch

from needle_gym.cli import run_command
from needle_gym.io import json_line
from needle_gym.progress import ProgressReporter
from needle_gym_agents.sb3 import TrainConfig, load
from needle_gym_agents.trainer import resume, train
from needle_gym_agents.training import EvaluationLog, checkpoints

SHORT = {"medium": "water", "env": {"time_limit_s": 0.5}}  # 10-step episodes
TINY_PPO = {"n_steps": 32, "batch_size": 32, "n_epochs": 1}


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_without_a_terminal_prints_a_line_per_tenth_and_no_carriage_returns():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressReporter(10_000, stream=out, clock=clock)
    for n in range(1, 10_001):
        clock.t += 0.001
        bar.update(n)
    bar.close()
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and len(lines) == 10
    assert lines[0].startswith("training: 1000/10000 steps (10%)")
    assert lines[-1].startswith("training: 10000/10000 steps (100%)")


def test_progress_without_a_terminal_prints_at_least_every_30_s_when_slow():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressReporter(1_000_000, stream=out, clock=clock)
    for n in range(1, 101):  # 100 steps in 100 s: 0.01 % of the run
        clock.t += 1.0
        bar.update(n)
    assert len(out.getvalue().splitlines()) == 3  # at 30, 60 and 90 s
    assert "training: 30/1000000 steps (0%), 1 steps/s" in out.getvalue()


def test_progress_on_a_terminal_redraws_at_most_every_2_s():
    out = FakeTTY()
    bar = ProgressReporter(100_000, stream=out, min_interval_s=2.0)
    for n in range(1, 100_001):  # a tight loop, well under 2 s
        bar.update(n)
    bar.close()
    assert out.getvalue().count("\r") <= 4  # start, end (and a redraw or two), not 100,000


def test_a_resumed_run_counts_on_from_its_steps():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressReporter(1_000, initial=500, stream=out, clock=clock)
    clock.t = 10.0
    bar.update(600)  # 100 steps of this session in 10 s
    bar.close()
    assert out.getvalue() == "training: 600/1000 steps (60%), 10 steps/s, elapsed 10 s, eta 40 s\n"


def _parameters(path):
    model, _ = load(path)
    return model.policy.state_dict()


def _same(a, b) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_the_same_seed_trains_the_same_policy(tmp_path):
    def run(seed, name):
        hyperparams = {"n_steps": 128, "batch_size": 64, "n_epochs": 2}
        cfg = TrainConfig(algo="ppo", total_timesteps=256, seed=seed, env=SHORT,
                          eval={"freq": 128, "episodes": 2}, hyperparams=hyperparams)  # fmt: skip
        return _parameters(train(cfg, tmp_path / name))

    first, again, other = run(0, "a"), run(0, "b"), run(1, "c")
    assert _same(first, again)
    assert not _same(first, other)
    evals = [json.loads((tmp_path / n / "evaluations.json").read_text()) for n in "ab"]
    assert evals[0]["rows"][-1]["return_mean"] == evals[1]["rows"][-1]["return_mean"]


def test_the_same_seed_trains_the_same_policy_in_one_update(tmp_path):
    """The quick version of the test above (one 32-step rollout, one update)."""
    def run(seed, name):
        cfg = TrainConfig(algo="ppo", total_timesteps=32, seed=seed, env=SHORT,
                          eval={"episodes": 1}, hyperparams=TINY_PPO)  # fmt: skip
        return _parameters(train(cfg, tmp_path / name))

    first = run(7, "a")
    assert _same(first, run(7, "b")) and not _same(first, run(8, "c"))


def test_resume_continues_from_the_last_checkpoint_to_the_total(tmp_path):
    cfg = TrainConfig(algo="ppo", total_timesteps=64, env=SHORT, eval={"freq": 32, "episodes": 1},
                      checkpoint={"freq": 32, "keep": 2}, hyperparams=TINY_PPO)  # fmt: skip
    train(cfg, tmp_path)
    assert [c.steps for c in checkpoints(tmp_path, "ppo")] == [32, 64]
    with pytest.raises(ValueError, match="at 64 steps already"):
        resume(tmp_path)
    path = resume(tmp_path, total_timesteps=128)
    model, meta = load(path)
    assert model.num_timesteps == 128 and meta["steps"] == 128 == meta["total_timesteps"]
    assert [c.steps for c in checkpoints(tmp_path, "ppo")] == [96, 128]  # the oldest pruned
    rows = json.loads((tmp_path / "evaluations.json").read_text())["rows"]
    assert [r["timesteps"] for r in rows] == [32, 64, 96, 128]
    assert meta["wall_time_s"] > rows[1]["wall_time_s"]  # the sessions' times add up
    with pytest.raises(FileNotFoundError, match="config.yaml"):
        resume(tmp_path / "nothing")


@pytest.mark.slow
def test_sac_checkpoints_its_replay_buffer_and_vecnormalize_and_resumes(tmp_path):
    hyperparams = {"learning_starts": 40, "buffer_size": 1000, "batch_size": 16}
    cfg = TrainConfig(algo="sac", total_timesteps=48, env=SHORT, normalize=True,
                      eval={"freq": 0, "episodes": 1}, checkpoint={"freq": 24, "keep": 1},
                      hyperparams=hyperparams)  # fmt: skip
    train(cfg, tmp_path)
    (last,) = checkpoints(tmp_path, "sac")
    assert last.steps == 48 and last.replay_buffer.is_file() and last.vec_normalize.is_file()
    path = resume(tmp_path, total_timesteps=56)
    model, meta = load(path)  # with the observation statistics applied
    assert meta["steps"] == 56 and meta["vecnormalize"] == "sac_vecnormalize.pkl"
    from stable_baselines3 import SAC

    (last,) = checkpoints(tmp_path, "sac")
    reloaded = SAC.load(last.model, device="cpu")
    reloaded.load_replay_buffer(last.replay_buffer)
    assert last.steps == 56 and reloaded.replay_buffer.size() == 56  # 48 + 8: kept across
    import gymnasium as gym

    env = gym.make("needle_gym:NeedleInsert-v0", **SHORT)
    obs, _ = env.reset(seed=5)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,)
    normalized, _ = model.model.predict(model.vec_normalize.normalize_obs(obs), deterministic=True)
    assert (action == normalized).all() and model.vec_normalize.obs_rms.count > 56


def test_the_best_evaluation_is_the_highest_success_then_return(tmp_path):
    log = EvaluationLog(tmp_path)
    row = {"timesteps": 1, "return_mean": 5.0, "success_rate": 0.2}
    assert log.add(row)
    assert not log.add({**row, "timesteps": 2, "return_mean": 9.0, "success_rate": 0.1})
    assert log.add({**row, "timesteps": 3, "return_mean": 1.0, "success_rate": 0.3})
    assert log.add({**row, "timesteps": 4, "return_mean": 2.0, "success_rate": 0.3})
    assert log.best["timesteps"] == 4
    resumed = EvaluationLog(tmp_path, resume_at=2)  # rows after the checkpoint are dropped
    assert [r["timesteps"] for r in resumed.rows] == [1, 2] and resumed.best["timesteps"] == 4


@pytest.mark.parametrize(("args", "message"), [
    (["--algo", "dqn"], "invalid choice: 'dqn'"),
    (["--algo", "ppo", "--scenario", "moving_targte"], "expected one of default, force"),
    (["--config", "/no/such/train.yaml"], "not found"),
    (["--scenario", "force"], "one of the arguments --algo --config --resume is required"),
    (["--config", "configs/train/ppo.yaml", "--scenario", "force"], "--scenario goes with --algo"),
    (["--algo", "ppo", "--eval-episodes", "0"], "eval.episodes=0"),
    (["--resume", "/no/such/run"], "is missing"),
])  # fmt: skip
def test_train_command_errors_are_clear(args, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        run_command("train", [*args, "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_the_command_offers_the_algorithms_of_the_library():
    from needle_gym.commands.train import ALGOS
    from needle_gym_agents.sb3 import ALGORITHMS

    assert ALGOS == ALGORITHMS


def test_train_command_trains_from_a_config_and_resumes(tmp_path, capsys):
    config = tmp_path / "tiny.yaml"
    cfg = TrainConfig(algo="ppo", total_timesteps=32, env=SHORT, eval={"episodes": 1},
                      hyperparams=TINY_PPO)  # fmt: skip
    config.write_text(json_line(cfg.to_dict()))  # JSON is YAML
    out = tmp_path / "runs"
    assert run_command("train", ["--config", str(config), "--eval-episodes", "2", "--timesteps",
                                 "40", "--out", str(out), "--json"]) == 0  # fmt: skip
    printed = capsys.readouterr()
    summary = json.loads(printed.out.strip().splitlines()[-1])
    assert "whole rollouts of 32 steps (n_steps x n_envs): it trains 64 steps" in printed.err
    (run_dir,) = out.iterdir()
    assert summary["model"] == str(run_dir / "ppo.zip") and summary["steps"] == 64
    meta = json.loads((run_dir / "ppo.json").read_text())
    assert meta["command"][:4] == ["needle-gym", "train", "--config", str(config)]
    assert meta["command"][-5:] == ["--timesteps", "40", "--out", str(out), "--json"]
    assert meta["config"]["eval"] == {"episodes": 2}
    assert run_command("train", ["--resume", str(run_dir), "--timesteps", "96"]) == 0
    assert "saved" in capsys.readouterr().out and load(run_dir / "ppo.zip")[1]["steps"] == 96


def test_progress_past_the_total_does_not_print_per_cent_lines():
    out, clock = io.StringIO(), FakeClock()
    bar = ProgressReporter(100, stream=out, clock=clock)
    for n in range(1, 2049):  # PPO finishing a 2,048-step rollout for a 100-step run
        clock.t += 0.001
        bar.update(n)
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 11 and lines[-1].startswith("training: 2048/100 steps")
    assert "eta 0 s" in lines[-1]
