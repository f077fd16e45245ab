"""Train a stable-baselines3 policy on NeedleInsert-v0, evaluated in the image loop (needs 'rl').

    needle-gym train --algo ppo [--scenario moving_target]    # configs/train/ppo/<scenario>.yaml
    needle-gym train --config configs/train/ppo.yaml [--timesteps 20000] [--json]
    needle-gym train --resume runs/<timestamp> [--timesteps 400000]
    needle-gym train --config configs/train/ppo/shipped_velocity.yaml --ship ppo_velocity

Saves ``runs/<timestamp>/<algo>.zip`` (+ ``.json``: config, command line, git commit, versions,
steps, wall time), ``best_model.zip``, ``evaluations.csv``, ``training_curve.png`` and
checkpoints; evaluate it against PD with ``needle-gym benchmark --agents pd,sb3:PATH.zip``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from needle_gym.commands.options import add_output_options, new_parser
from needle_gym.io import json_line, new_run_dir
from needle_gym_agents.callbacks import EvalSettings
from needle_gym_agents.sb3 import load, load_train_config, resolve_train_config
from needle_gym_agents.shipped import is_shipped_name, ship
from needle_gym_agents.trainer import resume, train

ALGOS = ("ppo", "sac", "td3", "recurrent_ppo")  # needle_gym_agents.sb3.ALGORITHMS


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym train``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--algo", choices=ALGOS, help="a shipped config: configs/train/ALGO/")
    what.add_argument("--config", help="a training YAML file (e.g. configs/train/ppo.yaml)")
    what.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its last checkpoint")
    p.add_argument("--scenario", default=None,
                   help="with --algo: a scenario name or YAML (default: default)")  # fmt: skip
    p.add_argument("--timesteps", type=int, default=None,
                   help="override the config's total_timesteps")  # fmt: skip
    p.add_argument("--seed", type=int, default=None, help="override the config's seed")
    p.add_argument("--n-envs", type=int, default=None, help="override the config's n_envs")
    p.add_argument("--eval-freq", type=int, default=None,
                   help="override eval.freq (steps between evaluations; 0: at the end)")
    p.add_argument("--eval-episodes", type=int, default=None,
                   help="override eval.episodes: episodes per evaluation")  # fmt: skip
    p.add_argument("--ship", metavar="NAME", default=None,
                   help="copy the run's best model into models/ as NAME (e.g. ppo_velocity)")
    add_output_options(p)
    return p


def _config(args: argparse.Namespace, p: argparse.ArgumentParser) -> Any:

    top = {"total_timesteps": args.timesteps, "seed": args.seed, "n_envs": args.n_envs}
    if args.scenario is not None and args.algo is None:
        p.error("--scenario goes with --algo (a --config file names its own scenario)")
    if args.config is not None and not Path(args.config).is_file():
        p.error(f"--config {args.config}: not found")
    try:
        if args.algo is not None:
            cfg = resolve_train_config(args.algo, args.scenario or "default", **top)
        else:
            cfg = load_train_config(args.config, **top)
        evals = {"freq": args.eval_freq, "episodes": args.eval_episodes}
        evals = {**cfg.eval, **{k: v for k, v in evals.items() if v is not None}}
        return replace(cfg, eval=evals)
    except (FileNotFoundError, ValueError) as exc:
        p.error(str(exc))


def _note_whole_rollouts(cfg: Any) -> None:
    """PPO collects whole rollouts: say so when the total is not a multiple of one."""
    if cfg.algo != "ppo":
        return
    rollout = int(cfg.hyperparams.get("n_steps", 2048)) * cfg.n_envs
    steps = -(-cfg.total_timesteps // rollout) * rollout
    if steps != cfg.total_timesteps:
        print(f"note: PPO collects whole rollouts of {rollout} steps (n_steps x n_envs): it "
              f"trains {steps} steps for total_timesteps={cfg.total_timesteps}",
              file=sys.stderr)  # fmt: skip


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym train`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    command = [*(prog or "needle-gym train").split(), *(sys.argv[1:] if argv is None else argv)]

    if args.ship is not None and not (is_shipped_name(args.ship) and "_" in args.ship):
        p.error(f"--ship {args.ship}: expected <algo>_<control_mode>, e.g. ppo_velocity")

    if args.resume is not None:
        if args.seed is not None or args.n_envs is not None or args.scenario is not None:
            p.error("--resume takes the run's own config; only --timesteps may change")
        try:
            path = resume(args.resume, total_timesteps=args.timesteps, command=command)
        except (FileNotFoundError, ValueError) as exc:
            p.error(str(exc))
    else:
        cfg = _config(args, p)
        _note_whole_rollouts(cfg)
        path = train(cfg, new_run_dir(args.out), command=command)
    _, meta = load(path)
    last, best = meta["evaluation"], meta["best_evaluation"]
    print(f"saved {path} ({meta['steps']} steps in {meta['wall_time_s']:.0f} s, of which "
          f"evaluations {meta['eval_time_s']:.0f} s; training {meta['steps_per_s']:.0f} "
          "steps/s)")  # fmt: skip
    episodes = EvalSettings.from_dict(meta["config"]["eval"]).episodes
    for name, row in (("last", last), ("best", best)):
        print(f"{name} evaluation at {row['timesteps']} steps ({episodes} episodes, "
              f"{meta['eval_env']}): return {row['return_mean']:.2f} +- {row['return_std']:.2f}, "
              f"success {row['success_rate']:.2f} [{row['success_ci95_low']:.2f}, "
              f"{row['success_ci95_high']:.2f}]")  # fmt: skip
    shipped = None
    if args.ship is not None:

        shipped = ship(path.with_name("best_model.zip"), args.ship)
        print(f"shipped the best model as {shipped}")
    if args.json:
        print(json_line({"model": str(path), "best_model": str(path.with_name("best_model.zip")),
                         "shipped": None if shipped is None else str(shipped),
                         "return_mean": last["return_mean"], "return_std": last["return_std"],
                         "success_rate": last["success_rate"], "best": best,
                         "steps": meta["steps"], "wall_time_s": meta["wall_time_s"]}))  # fmt: skip
    return 0
