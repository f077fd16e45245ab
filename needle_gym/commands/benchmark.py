"""Benchmark insertion agents in named scenarios, or measure the environment's speed.

    needle-gym benchmark [--scenarios all] [--agents pd,encoder_only] [--episodes 100]
                         [--backend processes|serial|ray] [--json]
    needle-gym benchmark --resume runs/20261222-040000      # finish a stopped benchmark
    needle-gym benchmark --list-scenarios
    needle-gym benchmark --speed [--json]

Writes ``runs/<timestamp>/``: report.md (the table with intervals, the scenarios, the
comparisons), results.json, records.csv (one row per episode), success.png, final_error.png,
tip_error_vs_time.png (the paper's Fig. 4) and performance_profile.png. From the start it holds
command.json (the options that decide the episodes), stamp.json (who measured: the code version
a published page names) and journal.jsonl (one line per finished episode), so that
``--resume <run folder>`` runs only the episodes a stopped benchmark had not finished. With
``--json`` the last stdout line is results.json's object:
``scenarios.<name>.<agent>.success_rate`` ..., ``backend``, ``records_digest``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from needle_gym.benchmark.headroom import GROUPS, scenario_group
from needle_gym.benchmark.report import (
    RESULT_HEADERS,
    plan_agents,
    results_rows,
    run_benchmark,
    write_report,
)
from needle_gym.benchmark.speed import SPEED_FIGURES, measure_speed, sensing_speed
from needle_gym.benchmark.verdict import headline_lines
from needle_gym.commands.options import (
    add_output_options,
    add_split_options,
    add_timeout_option,
    check_split_options,
    command_line,
    new_parser,
    restore_options,
)
from needle_gym.config import CONTROL_MODES, SENSING, TARGET_SENSING, TIP_SENSING
from needle_gym.envs.scenarios import get_scenario, scenario_names
from needle_gym.io import format_table, json_line, new_run_dir, write_json
from needle_gym.localization.plugins import make_localizer
from needle_gym.pages import stamp_run

# The library (the env, OpenCV, filterpy, matplotlib) is imported once the arguments parse, so
# that --help and argument errors are quick.
BACKENDS = ("serial", "processes", "ray")
# the options that decide a benchmark's episodes: saved in command.json, restored by --resume
RUN_OPTIONS = ("scenarios", "agents", "episodes", "split", "seed", "sensing", "tip_sensing",
               "target_sensing", "localizer")  # fmt: skip


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym benchmark``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--scenarios", default="all",
                   help="'all', 'headroom' (default and the scenarios with headroom, as "
                        "measured on test) or a comma-separated list of names or YAML paths")
    p.add_argument("--agents", "--agent", default="pd",
                   help="comma-separated: pd, encoder_only, dwell, ppo, sac, dagger (shipped "
                        "policies), constant:VALUE, sb3:PATH.zip, or "
                        "module:Name for your own controller (an object with predict(), a "
                        "class that makes one, or a function obs -> action)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes per scenario and agent (default: each scenario's own)")
    add_split_options(p)
    add_timeout_option(p)
    p.add_argument("--backend", choices=BACKENDS, default="processes",
                   help="where episodes run: here, one process per core, or Ray")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes or Ray CPUs (default: one per core)")
    p.add_argument("--ray-address", default=None,
                   help="join this Ray cluster ('auto', 'ray://host:10001') instead of a local one")
    p.add_argument("--sensing", choices=SENSING, default=None,
                   help="override every scenario's: the image loop, its fitted error model "
                        "(surrogate), or the truth plus noise (oracle); the last two make no frame")
    p.add_argument("--tip-sensing", choices=TIP_SENSING, default=None,
                   help="override every scenario's: the localizer, or the true tip")
    p.add_argument("--localizer", default=None,
                   help="override every scenario's localizer.name (gabor, fast, faithful, "
                        "hough, cnn or module:Class; the tuned baselines assume gabor)")
    p.add_argument("--target-sensing", choices=TARGET_SENSING, default=None,
                   help="override every scenario's: the detector, or the truth plus noise")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="finish the stopped benchmark of this run folder (its options, its "
                        "journal; the backend and workers may differ)")  # fmt: skip
    p.add_argument("--list-scenarios", action="store_true", help="list the scenarios and exit")
    p.add_argument("--speed", action="store_true", help="measure steps per second instead")
    p.add_argument("--control-mode", choices=CONTROL_MODES, default="velocity",
                   help="control mode of --speed")  # fmt: skip
    p.add_argument("--speed-steps", type=int, default=400, help="steps per env per round")
    p.add_argument("--speed-rounds", type=int, default=3, help="single/vector rounds (--speed)")
    add_output_options(p)
    return p


def scenario_list(text: str) -> list[str]:
    """The scenarios of ``--scenarios``: a group (``all``, ``headroom``) or a comma-separated
    list of names and YAML paths."""

    names = [s.strip() for s in text.split(",") if s.strip()]
    names = scenario_group(names[0]) if len(names) == 1 and names[0] in GROUPS else names
    for name in names:
        get_scenario(name)  # an unknown name or a bad file fails here, before any work
    return names


def list_scenarios() -> dict[str, Any]:
    """Print the shipped scenarios; returns them for the JSON line."""

    rows = []
    for name in scenario_names():
        s = get_scenario(name)
        rows.append((s.name, s.version, s.control_mode, s.episodes, s.summary))
    print(format_table(("scenario", "version", "control", "episodes", "what makes it hard"), rows))
    return {"scenarios": {r[0]: {"version": r[1], "control_mode": r[2], "episodes": r[3],
                                 "summary": r[4]} for r in rows}}  # fmt: skip


def env_overrides(sensing: dict[str, Any], localizer: str | None) -> dict[str, Any] | None:
    """The overrides every scenario gets from the command line (None: none)."""
    out: dict[str, Any] = {"env": sensing} if sensing else {}
    if localizer:
        out["localizer"] = {"name": localizer}
    return out or None


def benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Run the benchmark, write the run folder, print the table; returns the JSON result."""

    sensing = {k: v for k, v in (("sensing", args.sensing), ("tip_sensing", args.tip_sensing),
                                 ("target_sensing", args.target_sensing)) if v}  # fmt: skip
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    scenarios = [get_scenario(s) for s in scenario_list(args.scenarios)]
    plan_agents(scenarios, agents)  # one that cannot play stops the command: no run folder
    if args.localizer:  # a bad name, or cnn without its weights, stops it here too
        make_localizer(args.localizer)
    options = {k: getattr(args, k) for k in RUN_OPTIONS}
    out = Path(args.resume) if args.resume else new_run_dir(args.out)
    stamp_run(out, command_line("benchmark", options), resumed=bool(args.resume))  # first
    if not args.resume:
        write_json(out / "command.json", options)
    result = run_benchmark(scenarios, agents, args.episodes, args.seed,
                           args.backend, workers=args.workers, ray_address=args.ray_address,
                           env_overrides=env_overrides(sensing, args.localizer),
                           journal=out / "journal.jsonl", split=args.split,
                           episode_timeout_s=args.episode_timeout_s)  # fmt: skip
    verdict = write_report(result, out, plots=not args.no_plots)
    print(format_table(RESULT_HEADERS, results_rows(result.table)))
    if verdict:
        print("\n" + "\n".join(headline_lines(verdict)) + "\n")
    resumed = f", {result.resumed} from the journal" if result.resumed else ""
    print(f"{len(result.records)} episodes{resumed} in {result.wall_s:.0f} s on {args.backend}; "
          f"wrote {out}/ (report.md, results.json, records.csv, plots)")
    return {**result.to_json(), **({"verdict": verdict} if verdict else {}), "run_dir": str(out)}


def speed(args: argparse.Namespace) -> dict[str, Any]:
    """Measure the env's speed and print it; returns the JSON result."""

    if args.sensing not in (None, "image"):  # the fast sensing against the image loop
        result = sensing_speed(args.sensing, control_mode=args.control_mode, seed=args.seed,
                               steps=max(args.speed_steps, 2000), rounds=args.speed_rounds)
        keys = ("steps_per_s", "steps_per_s_image", "ratio", "reset_ms")
        print(format_table(("figure", "value"), [(k, result[k]) for k in keys]))
        return result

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
    for name in ("episodes", "workers", "speed_steps", "speed_rounds"):
        value = getattr(args, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be at least 1")
    check_split_options(p, args)
    if not args.episode_timeout_s > 0:
        p.error("--episode-timeout-s must be positive")
    try:
        if args.resume:
            restore_options(args, RUN_OPTIONS, "benchmark")
        if args.list_scenarios:
            result = list_scenarios()
        else:
            scenario_list(args.scenarios)
            result = speed(args) if args.speed else benchmark(args)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        p.error(str(exc))
    if args.json:
        print(json_line(result))
    errors = result.get("errors") or []
    if errors:  # the run is written, but it is no benchmark: say so in the exit code
        print(f"needle-gym benchmark: {len(errors)} episodes raised (first: "
              f"{errors[0]['agent']} in {errors[0]['scenario']}, seed {errors[0]['seed']}: "
              f"{errors[0]['error']})", file=sys.stderr)
        return 1
    return 0
