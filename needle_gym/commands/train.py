"""Train a stable-baselines3 policy on NeedleInsert-v0 and evaluate it (needs the 'rl' extra).

    needle-gym train --config configs/train/ppo.yaml [--timesteps 20000] [--json]

Saves ``runs/<timestamp>/<algo>.zip`` (+ ``.json``); evaluate it against PD with
``needle-gym benchmark --agent sb3:runs/<timestamp>/<algo>.zip``.
"""

from __future__ import annotations

import argparse

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.io import json_line, new_run_dir


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym train``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--config", required=True, help="a configs/train/*.yaml file")
    p.add_argument("--timesteps", type=int, default=None,
                   help="override the config's total_timesteps")  # fmt: skip
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    p.add_argument("--eval-episodes", type=int, default=5, help="evaluation episodes")
    add_output_options(p)
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym train`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    from agents.sb3 import evaluate, load, load_train_config, train

    try:
        cfg = load_train_config(args.config, total_timesteps=args.timesteps, seed=args.seed)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))
    path = train(cfg, new_run_dir(args.out))
    model, meta = load(path)
    mean, std = evaluate(model, meta["env"], args.eval_episodes, seed=cfg.seed + 10_000)
    print(f"saved {path}")
    print(f"evaluation over {args.eval_episodes} episodes: return {mean:.2f} +- {std:.2f}")
    if args.json:
        print(json_line({"model": str(path), "return_mean": mean, "return_std": std}))
    return 0
