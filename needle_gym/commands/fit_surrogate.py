"""Fit ``sensing="surrogate"``'s error model on image-loop frames, with plots of the fit.

    needle-gym fit-surrogate [--scenarios default,misaligned,...] [--episodes 30] [--workers 2]
                          [--install]

Writes ``runs/<timestamp>/``: surrogate.yaml (the model), frames.csv (the recorded frames) and
surrogate_fit.png (measured against modelled: detection against visible shaft length, and the
error distributions along and across the shaft). ``--install`` also writes the model to
``configs/surrogate/default.yaml``, the one the env loads by default.
"""

from __future__ import annotations

import argparse
from typing import Any

import yaml

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.config import config_dir
from needle_gym.envs import surrogate_fit as sf
from needle_gym.envs.surrogate_plots import plot_fit
from needle_gym.io import atomic_write, format_table, json_line, new_run_dir, write_csv

# insert_retract last: adding it kept the six before it on their seeds (they depend on the place)
DEFAULT_SCENARIOS = "default,misaligned,steep,moving_target,force,stiff,insert_retract"


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym fit-surrogate``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help="scenarios to record in")
    p.add_argument("--episodes", type=int, default=30, help="episodes per scenario")
    p.add_argument("--seed", type=int, default=0, help="recording seed (training range)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes recording the scenarios in parallel (the same frames)")
    p.add_argument("--frames", default=None,
                   help="fit again on a frames.csv of an earlier run instead of recording")
    p.add_argument("--install", action="store_true",
                   help="also write configs/surrogate/default.yaml (the env's default model)")
    add_output_options(p)
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym fit-surrogate`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be at least 1")
    if args.workers < 1:
        p.error("--workers must be at least 1")

    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    try:
        rows = (sf.read_frames(args.frames) if args.frames
                else sf.record_frames(scenarios, args.episodes, seed=args.seed,
                                   workers=args.workers))  # fmt: skip
    except (ValueError, FileNotFoundError, KeyError) as exc:
        p.error(str(exc))
    notes = {"scenarios": scenarios, "episodes_per_scenario": args.episodes, "seed": args.seed}
    model = sf.fit_model(rows, notes)
    out = new_run_dir(args.out)
    text = yaml.safe_dump(model, sort_keys=False)
    atomic_write(out / "surrogate.yaml", text)
    write_csv(out / "frames.csv", rows)
    summary = plot_fit(rows, model, out / "surrogate_fit.png")
    if args.install:
        atomic_write(config_dir() / "surrogate" / "default.yaml", text)
    print(format_table(("figure", "measured", "modelled"),
                       [(k, v["measured"], v["modelled"]) for k, v in summary.items()]))
    print(f"wrote {out}/ (surrogate.yaml, frames.csv, surrogate_fit.png)")
    result: dict[str, Any] = {"frames": len(rows), "summary": summary, "run_dir": str(out)}
    if args.json:
        print(json_line(result))
    return 0
