#!/usr/bin/env python
"""Benchmark insertion agents in the paper's five media, or measure the environment's speed.

    python scripts/benchmark.py [--agent pd] [--episodes 8] [--media gelatin agar ...] [--json]
    python scripts/benchmark.py --speed [--json]

Writes ``runs/<timestamp>/``: report.md (a table per medium), tip_error_vs_time.png (as the
paper's Fig. 4), force_vs_depth.png, success_by_medium.png and episode.gif (one episode with the
Fig. 3 overlay). With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import matplotlib
import numpy as np
from tqdm import tqdm

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import needle_gym  # noqa: E402, F401  (registers the environment)
from agents.pd import PDAgent  # noqa: E402
from needle_gym.config import MEDIA  # noqa: E402
from needle_gym.envs.vector import make_vec  # noqa: E402
from needle_gym.io import atomic_savefig, atomic_write, format_table, json_line, new_run_dir  # noqa: E402

METRICS = (
    "success_rate",
    "final_error_mm_median",
    "final_error_mm_p95",
    "tracking_rmse_mm",
    "time_to_target_s_median",
    "peak_force_n_median",
    "misaligned_frames",
    "episodes",
)


@dataclass
class EpisodeLog:
    """What one episode leaves for the report."""

    medium: str
    success: bool
    failure: str | None
    tolerance_mm: float
    time_s: list[float] = field(default_factory=list)
    tip_error_mm: list[float] = field(default_factory=list)
    kalman_error_mm: list[float] = field(default_factory=list)
    raw_error_mm: list[float] = field(default_factory=list)
    misaligned: list[bool] = field(default_factory=list)
    depth_mm: list[float] = field(default_factory=list)
    force_n: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)

    @property
    def time_to_target_s(self) -> float:
        """First time the tip came within the task's tolerance of the target."""
        pairs = zip(self.time_s, self.tip_error_mm, strict=True)
        hits = [t for t, e in pairs if e <= self.tolerance_mm]
        return hits[0] if hits else float("nan")


def make_agent(name: str, control_mode: str) -> Any:
    """``pd`` or ``sb3:PATH.zip`` (a policy saved by scripts/train.py)."""
    if name == "pd":
        return PDAgent.from_config(control_mode)
    if name.startswith("sb3:"):
        from agents.sb3 import load

        model, meta = load(name[4:])
        trained_mode = meta["env"].get("control_mode", "velocity")
        if trained_mode != control_mode:
            raise ValueError(f"{name} was trained with control_mode={trained_mode!r}")
        return model
    raise ValueError(f"--agent {name!r}: expected 'pd' or 'sb3:PATH.zip'")


def run_episode(env: gym.Env, agent: Any, seed: int, record: bool = False) -> EpisodeLog:
    obs, info = env.reset(seed=seed)
    tolerance = env.unwrapped.base_config.env.tolerance_mm
    log = EpisodeLog(info["params"]["medium"], False, None, tolerance)
    done = False
    while not done:
        action, _ = agent.predict(obs, deterministic=True)
        obs, _reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        loc = info["localizer"]
        log.time_s.append(info["time_s"])
        log.tip_error_mm.append(info["tip_error_mm"])
        log.kalman_error_mm.append(info["kalman_error_mm"])
        raw = np.nan
        if loc["detected"]:
            raw = float(np.linalg.norm(loc["tip_mm"] - info["true_tip_mm"]))
        log.raw_error_mm.append(raw)
        log.misaligned.append(info["misaligned"])
        log.depth_mm.append(info["depth_mm"])
        log.force_n.append(info["forces_n"].get("applied_n", 0.0))
        if record:
            log.frames.append(env.render())
    log.success, log.failure = bool(info["is_success"]), info["failure"]
    return log


def summarize(logs: list[EpisodeLog]) -> dict[str, float]:
    """The report's figures over a set of episodes."""
    final = np.array([lg.tip_error_mm[-1] for lg in logs])
    inplane = np.concatenate(
        [np.asarray(lg.kalman_error_mm)[~np.asarray(lg.misaligned)] for lg in logs]
    )
    ttt = np.array([lg.time_to_target_s for lg in logs])
    return {
        "success_rate": float(np.mean([lg.success for lg in logs])),
        "final_error_mm_median": float(np.median(final)),
        "final_error_mm_p95": float(np.percentile(final, 95)),
        "tracking_rmse_mm": float(np.sqrt(np.mean(inplane**2))) if inplane.size else float("nan"),
        "time_to_target_s_median": float(np.nanmedian(ttt)) if np.isfinite(ttt).any() else None,
        "peak_force_n_median": float(np.median([max(np.abs(lg.force_n)) for lg in logs])),
        "misaligned_frames": int(sum(sum(lg.misaligned) for lg in logs)),
        "episodes": len(logs),
    }


def plot_tip_error(logs_by_medium: dict[str, list[EpisodeLog]], path: Path) -> None:
    fig, axes = plt.subplots(len(logs_by_medium), 1, figsize=(9, 2.2 * len(logs_by_medium)),
                             sharex=True, squeeze=False)  # fmt: skip
    for ax, (medium, logs) in zip(axes[:, 0], logs_by_medium.items(), strict=True):
        lg = logs[0]
        t = np.asarray(lg.time_s)
        ax.plot(t, lg.raw_error_mm, "+", ms=4, color="tab:grey", label="localizer '*'")
        ax.plot(t, lg.kalman_error_mm, "-", color="tab:blue", label="Kalman 'o'")
        mis = np.asarray(lg.misaligned)
        if mis.any():
            ax.fill_between(t, 0, 1, where=mis, transform=ax.get_xaxis_transform(),
                            color="tab:red", alpha=0.15, label="misaligned")  # fmt: skip
        ax.set_ylabel(f"{medium}\nerror (mm)")
        ax.set_ylim(bottom=0)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Tip estimation error against time (first episode per medium; cf. Fig. 4)")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def plot_force(logs_by_medium: dict[str, list[EpisodeLog]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 5))
    for medium, logs in logs_by_medium.items():
        ax.plot(logs[0].depth_mm, logs[0].force_n, label=medium)
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("applied force (N)")
    ax.legend()
    ax.set_title("Needle force against depth (first episode per medium)")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def plot_success(table: dict[str, dict[str, float]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4))
    media = list(table)
    ax.bar(media, [table[m]["success_rate"] for m in media], color="tab:green")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title("PD success by medium")
    atomic_savefig(fig, path, dpi=100)
    plt.close(fig)


def write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    import imageio.v3 as iio

    small = [cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2)) for f in frames[::2]]
    data = iio.imwrite("<bytes>", np.stack(small), extension=".gif", duration=2000 / fps, loop=0)
    atomic_write(path, data)


def report_markdown(table: dict[str, dict[str, float]], args: argparse.Namespace) -> str:
    rows = [[m, *[table[m][k] for k in METRICS]] for m in table]
    header = "| medium | " + " | ".join(METRICS) + " |"
    sep = "|" + "---|" * (len(METRICS) + 1)

    def cell(v: Any) -> str:
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = [f"# Benchmark: agent `{args.agent}`, {args.control_mode} control", "",
             f"{args.episodes} seeded episodes per medium (seed {args.seed}).", "", header, sep]
    lines += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
    lines += ["", "Plots: tip_error_vs_time.png, force_vs_depth.png, success_by_medium.png; "
              "one episode: episode.gif."]  # fmt: skip
    return "\n".join(lines) + "\n"


def benchmark(args: argparse.Namespace) -> dict[str, Any]:
    agent = make_agent(args.agent, args.control_mode)
    logs_by_medium: dict[str, list[EpisodeLog]] = {}
    total = len(args.media) * args.episodes
    bar = tqdm(total=total, desc="episodes", file=sys.stderr)
    for medium in args.media:
        env = gym.make("NeedleInsert-v0", medium=medium, control_mode=args.control_mode,
                       render_mode="rgb_array")  # fmt: skip
        logs = []
        for i in range(args.episodes):
            record = medium == args.media[0] and i == 0 and not args.no_gif
            logs.append(run_episode(env, agent, args.seed + 1000 * MEDIA.index(medium) + i, record))
            bar.update()
        env.close()
        logs_by_medium[medium] = logs
    bar.close()
    table = {m: summarize(lg) for m, lg in logs_by_medium.items()}
    table["overall"] = summarize([lg for logs in logs_by_medium.values() for lg in logs])
    out = new_run_dir(args.out)
    plot_tip_error(logs_by_medium, out / "tip_error_vs_time.png")
    plot_force(logs_by_medium, out / "force_vs_depth.png")
    plot_success({m: table[m] for m in logs_by_medium}, out / "success_by_medium.png")
    first = logs_by_medium[args.media[0]][0]
    if first.frames:
        write_gif(first.frames, out / "episode.gif", fps=20.0)
    atomic_write(out / "report.md", report_markdown(table, args))
    print(format_table(("medium", *METRICS), [[m, *table[m].values()] for m in table]))
    print(f"wrote {out}/ (report.md, plots, episode.gif)")
    overall = table.pop("overall")
    return {"by_medium": table, "overall": overall, "run_dir": str(out)}


def vec_steps_per_s(venv: gym.vector.VectorEnv, agent: Any, args: argparse.Namespace) -> float:
    """Environment steps per second of a vector env driven by ``agent`` (after a warm-up)."""
    obs, _ = venv.reset(seed=args.seed)
    for _ in range(10):  # the workers' first frames build their renderers' caches
        obs, *_ = venv.step(agent.predict(obs)[0])
    t0 = time.perf_counter()
    for _ in range(args.speed_steps):
        obs, *_ = venv.step(agent.predict(obs)[0])
    rate = venv.num_envs * args.speed_steps / (time.perf_counter() - t0)
    venv.close()
    return rate


def single_steps_per_s(
    env: gym.Env, agent: Any, obs: np.ndarray, steps: int, stage: dict[str, list[float]]
) -> tuple[float, np.ndarray]:
    """Steps per second of one env driven by ``agent`` (resets included); collects stage times."""
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(agent.predict(obs)[0])
        for k, v in info["stage_ms"].items():
            stage.setdefault(k, []).append(v)
        if term or trunc:
            obs, _ = env.reset()
    return steps / (time.perf_counter() - t0), obs


def speed(args: argparse.Namespace) -> dict[str, Any]:
    """Environment steps per second: one env with the full image loop, and two async envs.

    ``steps_per_s_vec2`` uses :func:`needle_gym.envs.vector.make_vec` (AsyncVectorEnv with workers
    that wait hot between steps), ``steps_per_s_vec2_plain`` gymnasium's ``make_vec`` as is.
    The three are measured in turn, ``--speed-rounds`` times; each figure is the median over the
    rounds and each ratio the median of the rounds' own ratios (the machine's speed drifts, so
    a ratio compares measurements taken seconds apart). ``reset_ms``: the median wall time of
    20 unseeded resets of the warm single env.
    """
    cv2.setNumThreads(1)
    agent = make_agent("pd", args.control_mode)
    kwargs = {"medium": "gelatin", "control_mode": args.control_mode}
    env = gym.make("NeedleInsert-v0", env={"info_stage_ms": True}, **kwargs)
    obs, _ = env.reset(seed=args.seed)
    stage: dict[str, list[float]] = {}
    rounds: list[tuple[float, float, float]] = []
    for _ in tqdm(range(args.speed_rounds), desc="speed rounds"):
        single, obs = single_steps_per_s(env, agent, obs, args.speed_steps, stage)
        hot = vec_steps_per_s(make_vec(2, **kwargs), agent, args)
        plain = vec_steps_per_s(
            gym.make_vec("NeedleInsert-v0", 2, vectorization_mode="async", **kwargs), agent, args
        )
        rounds.append((single, hot, plain))
    reset_ms = []
    for _ in range(20):  # warm by now; unseeded, each draws a new episode as in training
        t1 = time.perf_counter()
        env.reset()
        reset_ms.append((time.perf_counter() - t1) * 1e3)
    env.close()
    r = np.array(rounds)
    result = {
        "steps_per_s": float(np.median(r[:, 0])),
        "steps_per_s_vec2": float(np.median(r[:, 1])),
        "vec2_ratio": float(np.median(r[:, 1] / r[:, 0])),
        "steps_per_s_vec2_plain": float(np.median(r[:, 2])),
        "vec2_plain_ratio": float(np.median(r[:, 2] / r[:, 0])),
        "rounds": [[round(float(x), 1) for x in row] for row in rounds],
        "stage_ms": {k: float(np.median(v)) for k, v in stage.items()},
        "reset_ms": float(np.median(reset_ms)),
    }
    rows = [(k, result[k]) for k in ("steps_per_s", "steps_per_s_vec2", "vec2_ratio",
                                     "steps_per_s_vec2_plain", "vec2_plain_ratio", "reset_ms")]
    rows += [(f"stage_ms.{k}", v) for k, v in result["stage_ms"].items()]
    print(format_table(("figure", "value"), rows))
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agent", default="pd", help="pd, or sb3:PATH.zip from scripts/train.py")
    p.add_argument("--control-mode", choices=("velocity", "force"), default="velocity")
    p.add_argument("--episodes", type=int, default=8, help="episodes per medium")
    p.add_argument("--media", nargs="+", choices=MEDIA, default=list(MEDIA))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs")
    p.add_argument("--no-gif", action="store_true")
    p.add_argument("--speed", action="store_true", help="measure steps per second instead")
    p.add_argument("--speed-steps", type=int, default=400, help="steps per env per round")
    p.add_argument("--speed-rounds", type=int, default=3, help="single/vector rounds (--speed)")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    args = p.parse_args(argv)
    for name in ("episodes", "speed_steps", "speed_rounds"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    result = speed(args) if args.speed else benchmark(args)
    if args.json:
        print(json_line(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
