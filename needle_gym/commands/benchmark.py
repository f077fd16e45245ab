"""Benchmark insertion agents in the paper's five media, or measure the environment's speed.

    needle-gym benchmark [--agent pd] [--episodes 8] [--media gelatin agar ...] [--json]
    needle-gym benchmark --speed [--json]

Writes ``runs/<timestamp>/``: report.md (a table per medium), tip_error_vs_time.png (as the
paper's Fig. 4), force_vs_depth.png, success_by_medium.png and episode.gif (one episode with the
Fig. 3 overlay). With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
from typing import Any

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.config import CONTROL_MODES, MEDIA, TARGET_SENSING, TIP_SENSING
from needle_gym.io import atomic_write, format_table, json_line, new_run_dir

# The library (the env, OpenCV, filterpy, matplotlib) is imported once the arguments parse, so
# that --help and argument errors are quick.


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym benchmark``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--agent", default="pd",
                   help="pd, constant:VALUE, sb3:PATH.zip (from needle-gym train), or "
                        "module:Name for your own controller (an object with predict(), a "
                        "class that makes one, or a function obs -> action)")  # fmt: skip
    p.add_argument("--control-mode", choices=CONTROL_MODES, default="velocity",
                   help="what the action commands")  # fmt: skip
    p.add_argument("--episodes", type=int, default=8, help="episodes per medium")
    p.add_argument("--tip-sensing", choices=TIP_SENSING, default="image",
                   help="what the Kalman tip tracker is fed: the localizer, or the true tip")
    p.add_argument("--target-sensing", choices=TARGET_SENSING, default="image",
                   help="the target from the detector, or the truth plus noise")  # fmt: skip
    p.add_argument("--media", nargs="+", choices=MEDIA, default=list(MEDIA), help="media to run")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    p.add_argument("--no-gif", action="store_true", help="do not record episode.gif")
    p.add_argument("--speed", action="store_true", help="measure steps per second instead")
    p.add_argument("--speed-steps", type=int, default=400, help="steps per env per round")
    p.add_argument("--speed-rounds", type=int, default=3, help="single/vector rounds (--speed)")
    add_output_options(p)
    return p


def benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Run the episodes, write the run folder, print the table; returns the JSON result."""
    from needle_gym.evaluation import (
        METRICS,
        benchmark_report,
        make_agent,
        plots,
        run_episodes,
        summarize_by_medium,
    )

    agent = make_agent(args.agent, args.control_mode)
    sensing = {"tip_sensing": args.tip_sensing, "target_sensing": args.target_sensing}
    logs_by_medium = run_episodes(agent, args.media, args.episodes, seed=args.seed,
                                  control_mode=args.control_mode,
                                  record_first=not args.no_gif, env_overrides=sensing)  # fmt: skip
    table = summarize_by_medium(logs_by_medium)
    out = new_run_dir(args.out)
    plots.plot_tip_error(logs_by_medium, out / "tip_error_vs_time.png")
    plots.plot_force(logs_by_medium, out / "force_vs_depth.png")
    plots.plot_success({m: table[m] for m in logs_by_medium}, out / "success_by_medium.png",
                       agent="PD" if args.agent == "pd" else args.agent)  # fmt: skip
    first = logs_by_medium[args.media[0]][0]
    if first.frames:
        plots.write_gif(first.frames, out / "episode.gif", fps=20.0)
    report = benchmark_report(table, agent=args.agent, control_mode=args.control_mode,
                              episodes=args.episodes, seed=args.seed)  # fmt: skip
    atomic_write(out / "report.md", report)
    print(format_table(("medium", *METRICS), [[m, *table[m].values()] for m in table]))
    print(f"wrote {out}/ (report.md, plots, episode.gif)")
    overall = table.pop("overall")
    return {"by_medium": table, "overall": overall, "agent": args.agent, **sensing,
            "run_dir": str(out)}


def speed(args: argparse.Namespace) -> dict[str, Any]:
    """Measure the env's speed and print it; returns the JSON result."""
    from needle_gym.evaluation.speed import SPEED_FIGURES, measure_speed

    result = measure_speed(control_mode=args.control_mode, seed=args.seed,
                           steps=args.speed_steps, rounds=args.speed_rounds)  # fmt: skip
    rows = [(k, result[k]) for k in SPEED_FIGURES]
    rows += [(f"stage_ms.{k}", v) for k, v in result["stage_ms"].items()]
    rows += [(f"image_obs_ms.{k}", v) for k, v in result["image_obs_ms"].items()]
    print(format_table(("figure", "value"), rows))
    return result


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym benchmark`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    for name in ("episodes", "speed_steps", "speed_rounds"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    result = speed(args) if args.speed else benchmark(args)
    if args.json:
        print(json_line(result))
    return 0
