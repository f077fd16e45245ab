#!/usr/bin/env python
"""Train a stable-baselines3 policy on NeedleInsert-v0 and evaluate it.

    python scripts/train.py --config configs/train/ppo.yaml [--timesteps 20000] [--json]

Saves ``runs/<timestamp>/<algo>.zip`` (+ ``.json``); evaluate it against PD with
``scripts/benchmark.py --agent sb3:runs/<timestamp>/<algo>.zip``.
"""

from __future__ import annotations

import argparse
import sys

from agents.sb3 import evaluate, load, load_train_config, train
from needle_gym.io import json_line, new_run_dir


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", required=True, help="a configs/train/*.yaml file")
    p.add_argument("--timesteps", type=int, default=None, help="override total_timesteps")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--eval-episodes", type=int, default=5)
    p.add_argument("--out", default="runs")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    args = p.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
