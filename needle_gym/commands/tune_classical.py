"""Tune the classical ladder (PD, PID, the dwell rule) per scenario and per training mixture.

    needle-gym tune-classical [--targets default,stiff] [--workers 2] [--json]
    needle-gym tune-classical --resume runs/tuning-<timestamp>     # finish a stopped run

One budget for every controller (``configs/tuning/classical.yaml``): a seeded Optuna search on
surrogate episodes, the best candidates re-scored in the image loop, the winner scored with
oracle sensing; every episode on the ``tune`` split (tuning never runs on ``test``). Writes
``configs/agents/tuned/<target>.yaml`` (the gains ``best_classical`` and ``upper_bound`` pick
from) and, with ``--markdown docs/baselines.md``, publishes the table. Needs the ``tune`` extra
(Optuna). With ``--json`` the last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from needle_gym.commands.options import add_markdown_option, new_parser
from needle_gym.io import format_table, json_line, new_run_dir, write_json
from needle_gym.pages import DATA, publish, stamp
from needle_gym.workers import default_workers
from needle_gym_agents.gain_search import (
    default_config_path,
    is_finite_summary,
    load_tuning_config,
    run_tuning,
    summarize,
    targets_of,
    units_of,
    write_tuned,
)

RUN_OPTIONS = ("config", "targets")


def with_earlier_targets(summary: dict, data_file: Path) -> dict:
    """``summary`` with the targets of the page's earlier data that this run did not tune, when
    that run had the same budget (a run of a few targets adds to the page, never drops rows)."""
    if not data_file.is_file():
        return summary
    earlier = json.loads(data_file.read_text())["result"]
    if earlier.get("budget_sha256") != summary["budget_sha256"]:
        return summary
    return {**summary, "targets": {**earlier["targets"], **summary["targets"]}}


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym tune-classical``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=default_config_path(),
                   help="the budget, the ranges and the targets")  # fmt: skip
    p.add_argument("--targets", default=None,
                   help="comma-separated scenarios or mixtures of the config, or all (the "
                        "default; with --resume: the stopped run's, or a subset of them whose "
                        "units its journal holds, to write their files now)")  # fmt: skip
    p.add_argument("--workers", type=int, default=default_workers(),
                   help="worker processes (one unit each at a time)")  # fmt: skip
    p.add_argument("--tuned-dir", type=Path, default=None,
                   help="where the tuned files go (default: configs/agents/tuned)")
    p.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR",
                   help="finish a stopped run: its options, and the units its journal holds")
    p.add_argument("--out", default="runs", help="parent folder of the run folder")
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    add_markdown_option(p, "docs/baselines.md")
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym tune-classical`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error("--workers must be at least 1")
    if args.resume is not None:
        saved = args.resume / "command.json"
        if not saved.is_file():
            p.error(f"--resume {args.resume}: no command.json there (not a tuning run folder)")
        options = json.loads(saved.read_text())
        args.config = Path(options["config"])
        args.targets = args.targets or options["targets"]
    args.targets = args.targets or "all"
    try:
        import optuna  # noqa: F401  (the `tune` extra: say so before any work)
    except ImportError:
        print("tune-classical needs Optuna: pip install 'needle_gym[tune]'", file=sys.stderr)
        return 2
    try:
        cfg = load_tuning_config(args.config)
        names = None if args.targets == "all" else [t for t in args.targets.split(",") if t]
        targets = targets_of(cfg, names)
    except (OSError, ValueError) as exc:
        print(f"tune-classical: {exc}", file=sys.stderr)
        return 2
    run_dir = args.resume or new_run_dir(args.out)
    if args.resume is None:
        # the targets by name, never "all": a resumed run tunes what it started with, not a
        # scenario added to the suite since
        listed = args.targets if names else ",".join(t.name for t in targets)
        write_json(run_dir / "command.json", {"config": str(args.config), "targets": listed})
    units = units_of(cfg, targets)
    print(f"tuning {len(units)} units ({len(targets)} targets) in {run_dir}", file=sys.stderr)
    start = time.perf_counter()
    results = run_tuning(cfg, targets, run_dir, workers=args.workers,
                         progress=not args.no_progress)  # fmt: skip
    summary = summarize(cfg, targets, results)
    if not is_finite_summary(summary):
        print("tune-classical: a score is not finite; nothing written", file=sys.stderr)
        return 1
    command = ["needle-gym", "tune-classical", *(argv if argv is not None else sys.argv[1:])]
    summary["run_dir"] = str(run_dir)  # its journal: every unit's candidates and wall time
    stamped = stamp(command)  # before any file is written
    paths = write_tuned(summary, stamped, args.tuned_dir)
    summary["wall_s"] = time.perf_counter() - start
    write_json(run_dir / "tuning.json", summary)
    rows = [[name, c, u["category"], f"{u['tune_score']:.3f}", f"{u['tune_success_rate']:.2f}",
             f"{u['oracle_score']:.3f}", ", ".join(f"{k}={v:.3g}" for k, v in u["gains"].items()),
             ("best" if c == t["best_classical"] else "") +
             (" bound" if c == t["upper_bound"] else "")]
            for name, t in summary["targets"].items()
            for c, u in t["controllers"].items()]  # fmt: skip
    print(format_table(("target", "controller", "category", "tune score", "tune success",
                        "oracle score", "gains", "pick"), rows))  # fmt: skip
    print(f"wrote {len(paths)} tuned files to {paths[0].parent}")
    if args.markdown is not None:
        published = with_earlier_targets(summary, args.markdown.parent / DATA / "tuning.json")
        print(f"wrote {publish(args.markdown, 'tuning', published, command, stamped=stamped)}")
    if args.json:
        print(json_line(summary))
    return 0
