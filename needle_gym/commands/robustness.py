"""Robustness sweeps: perturbation axes x levels x localizers x trackers, PD in closed loop.

    needle-gym robustness --preset quick [--json]          # a few minutes on 2 cores
    needle-gym robustness --preset full --backend ray      # every level, 30 episodes per cell
    needle-gym robustness --axes latency,needle_echo --localizers oracle,fast,faithful
                          --trackers raw,kalman,gated --episodes 20
    needle-gym robustness --list-axes
    needle-gym robustness --resume runs/20261215-170000      # finish a stopped sweep

Writes ``runs/<timestamp>/``: report.md (the breaking-point table, every cell), results.json,
cells.csv (one row per cell), records.csv (one row per episode), success_vs_level.png (Wilson
bands, one panel per axis, one line per localizer) and final_error_vs_level.png; from the start,
command.json (the sweep's options), stamp.json (the code and machine that started it: a page it
publishes, even after a resume, names them) and journal.jsonl (one line per finished episode), so
that ``--resume <run folder>`` runs only the episodes a stopped sweep had not finished. With
``--json`` the last stdout line is results.json's object: ``axes.<axis>.levels``,
``axes.<axis>.<localizer>.success_rate`` (one per level), ``.success_ci95``,
``.final_error_mm_median``, ..., and ``breaking_points.<axis>.<localizer>``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from needle_gym.benchmark.robustness import (
    PRESETS,
    breaking_headers,
    breaking_rows,
    load_axes,
    localizer_overrides,
    preset_levels,
    run_sweep,
    tracker_overrides,
    write_sweep,
)
from needle_gym.benchmark.robustness_plots import plot_success_vs_level
from needle_gym.commands.options import (
    add_output_options,
    add_split_options,
    add_timeout_option,
    check_split_options,
    command_line,
    new_parser,
    restore_options,
)
from needle_gym.config import LOCALIZER_NAMES
from needle_gym.io import format_table, json_line, new_run_dir, write_json
from needle_gym.pages import check_page, publish, stamp, stamp_run

BACKENDS = ("serial", "processes", "ray")
PRESET_NAMES = ("quick", "full")
# the options that decide a sweep's episodes: saved in command.json, restored by --resume
SWEEP_OPTIONS = ("preset", "axes", "levels", "localizers", "trackers", "episodes", "agent",
                 "axes_file", "split", "seed")  # fmt: skip


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym robustness``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--preset", choices=PRESET_NAMES, default="quick",
                   help="quick: every axis at 3 levels, 4 episodes, oracle and fast; full: every "
                        "level, 30 episodes, oracle, fast, faithful and hough (the options "
                        "below override it)")  # fmt: skip
    p.add_argument("--axes", default="all", help="'all' or a comma-separated list of axes")
    p.add_argument("--levels", default=None,
                   help="'all', 'ends' (first, middle, last) or comma-separated level indices "
                        "(default: the preset's)")  # fmt: skip
    p.add_argument("--localizers", default=None,
                   help=f"comma-separated: {', '.join(LOCALIZER_NAMES)}, or a plug-in's "
                        "module:Class (default: the preset's)")  # fmt: skip
    p.add_argument(
        "--trackers",
        default="gated",
        help="comma-separated tracker modes: raw, kalman, gated (the tracker's share)",
    )
    p.add_argument("--episodes", type=int, default=None, help="per cell (default: the preset's)")
    p.add_argument("--agent", default="pd", help="the agent (as in needle-gym benchmark)")
    p.add_argument("--axes-file", default=None, help="an axes YAML (default: the shipped one)")
    add_split_options(p)
    add_timeout_option(p)
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="processes",
        help="where episodes run: here, one process per core, or Ray",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes or Ray CPUs (default: one per core)",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="join this Ray cluster ('auto', 'ray://host:10001') instead of a local one",
    )
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    p.add_argument("--list-axes", action="store_true", help="list the axes and exit")
    p.add_argument("--resume", default=None, metavar="RUN_DIR",
                   help="finish the stopped sweep of this run folder (its options, its journal; "
                        "only --backend, --workers and --ray-address may change)")  # fmt: skip
    add_output_options(p)
    p.add_argument("--markdown", type=Path, default=None, metavar="PAGE",
                   help="publish the imaging axes' breaking points and success plot to "
                        "docs/learned_localizer.md")  # fmt: skip
    return p


def publish_sweep(page: Path, result: Any, stamped: dict[str, Any]) -> Path:
    """The imaging axes of a sweep on the learned-localizer page: the breaking points (data)
    and success against level (a figure beside the page)."""
    table = {k: v for k, v in result.table().items() if v["imaging"]}
    figure = f"{page.stem}_robustness.png"
    plot_success_vs_level(table, result.series, page.parent / figure)
    return publish(page, "robustness", {**result.to_json(), "axes": table}, figure=figure,
                   stamped=stamped)


def page_stamp(started: dict[str, Any] | None, args: argparse.Namespace) -> dict[str, Any]:
    """The stamp of the page a sweep publishes: the run folder's own (when the sweep started,
    the code that ran it, :func:`~needle_gym.pages.stamp_run`), naming the page; for a sweep
    made before run folders kept a stamp, now, naming the resume that finished it."""
    page = ["--markdown", str(args.markdown)]
    if started is not None:
        return {**started, "command": " ".join([started["command"], *page])}
    sweep = command_line("robustness", {n: getattr(args, n) for n in SWEEP_OPTIONS})
    return stamp([*sweep, *page, f"(finished by --resume {args.resume})"])


def _names(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def chosen_axes(args: argparse.Namespace) -> tuple[str, dict[str, Any]]:
    """The scenario and the axes (with the chosen levels) of the command line."""

    scenario, axes = load_axes(args.axes_file)
    names = list(axes) if args.axes == "all" else _names(args.axes)
    unknown = [n for n in names if n not in axes]
    if unknown:
        raise ValueError(f"--axes: unknown axis {unknown[0]!r}; one of {', '.join(axes)}")
    levels = args.levels or PRESETS[args.preset]["levels"]
    out = {}
    for name in names:
        axis = axes[name]
        if levels in ("all", "ends"):
            idx = preset_levels(axis, levels)
        else:
            idx = [int(i) for i in _names(levels)]
            bad = [i for i in idx if not 0 <= i < len(axis.levels)]
            if bad:
                raise ValueError(f"--levels: index {bad[0]} outside 0..{len(axis.levels) - 1} "
                                 f"of axis {name!r}")  # fmt: skip
        out[name] = axis.subset(idx)
    return scenario, out


def list_axes(args: argparse.Namespace) -> dict[str, Any]:
    """Print the axes; returns them for the JSON line."""

    _, axes = load_axes(args.axes_file)
    rows = [(a.name, a.unit, "yes" if a.imaging else "", ", ".join(f"{v:g}" for v in a.values),
             a.summary) for a in axes.values()]  # fmt: skip
    print(format_table(("axis", "unit", "imaging", "levels", "what it perturbs"), rows))
    return {"axes": {a.name: {"unit": a.unit, "imaging": a.imaging, "levels": a.values,
                              "summary": a.summary} for a in axes.values()}}  # fmt: skip


def robustness(args: argparse.Namespace) -> dict[str, Any]:
    """Run the sweep, write the run folder, print the breaking points; returns the JSON."""

    preset = PRESETS[args.preset]
    scenario, axes = chosen_axes(args)
    localizers = _names(args.localizers) if args.localizers else list(preset["localizers"])
    episodes = args.episodes or preset["episodes"]
    options = {k: getattr(args, k) for k in SWEEP_OPTIONS}
    if args.resume:
        out = Path(args.resume)
    else:
        out = new_run_dir(args.out)
        write_json(out / "command.json", options)
    started = stamp_run(out, command_line("robustness", options), resumed=bool(args.resume))
    result = run_sweep(axes, localizers, _names(args.trackers), episodes, args.seed,
                       args.backend, scenario=scenario, agent=args.agent, workers=args.workers,
                       ray_address=args.ray_address, preset=args.preset,
                       journal=out / "journal.jsonl", split=args.split,
                       episode_timeout_s=args.episode_timeout_s)  # fmt: skip
    write_sweep(result, out, plots=not args.no_plots)
    if args.markdown is not None:
        print(f"wrote {publish_sweep(args.markdown, result, page_stamp(started, args))}")
    print(format_table(breaking_headers(result), breaking_rows(result)))
    for problem in result.sanity():
        print(f"sanity: {problem}")
    n = sum(len(rs) for rs in result.records)
    resumed = f", {result.resumed} from the journal" if result.resumed else ""
    print(
        f"{n} episodes ({result.distinct} distinct{resumed}) in {len(result.cells)} cells in "
        f"{result.wall_s:.0f} s on "
        f"{args.backend}; "
        f"wrote {out}/ (report.md, results.json, cells.csv, records.csv, plots)"
    )
    return {**result.to_json(), "run_dir": str(out)}


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym robustness`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    for name in ("episodes", "workers"):
        value = getattr(args, name)
        if value is not None and value < 1:
            p.error(f"--{name} must be at least 1")
    check_split_options(p, args)
    if args.markdown is not None:
        try:
            check_page(args.markdown, "robustness")
        except ValueError as exc:
            p.error(str(exc))
    if not args.episode_timeout_s > 0:
        p.error("--episode-timeout-s must be positive")
    try:
        if args.resume:
            restore_options(args, SWEEP_OPTIONS, "sweep")
        if args.list_axes:
            result = list_axes(args)
        else:
            _, axes = chosen_axes(args)  # a bad axis, level or name fails here, before any work
            if args.markdown is not None and not any(a.imaging for a in axes.values()):
                raise ValueError(f"--markdown {args.markdown}: the page compares localizers on "
                                 "the imaging axes, and this sweep has none")  # fmt: skip
            for name in _names(args.localizers or ""):
                localizer_overrides(name)
            for mode in _names(args.trackers):
                tracker_overrides(mode)
            result = robustness(args)
    except (ValueError, FileNotFoundError, ImportError) as exc:
        p.error(str(exc))
    if args.json:
        print(json_line(result))
    errors = result.get("errors") or []
    if errors:  # the sweep is written, but its cells are short of episodes: say so
        print(f"needle-gym robustness: {len(errors)} episodes raised (first: {errors[0]['cell']}, "
              f"seed {errors[0]['seed']}: {errors[0]['error']})", file=sys.stderr)
        return 1
    return 0
