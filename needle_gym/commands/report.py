"""Publish a benchmark run to the docs: `needle-gym report RUN_DIR --markdown docs/results.md`.

Copies the run folder's results.json (the command that made it from its command.json) into the
page's data folder (``docs/data/results.json``, stamped) and rebuilds the page from it
(:mod:`needle_gym.pages`), with the verdict on learning where ``best_classical`` ran
(:mod:`needle_gym.benchmark.verdict`); ``--readme README.md`` also rewrites the README's
headline block from the page's data. Without ``--markdown`` it prints the run's table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from needle_gym.benchmark.report import RESULT_HEADERS, results_rows
from needle_gym.benchmark.verdict import verdict_of
from needle_gym.commands.options import command_line, new_parser
from needle_gym.io import atomic_write, format_table, json_line
from needle_gym.pages import check_page, headline_span, publish, run_stamp, write_headline

DESCRIPTION = "Publish a benchmark run folder's results to a docs page."


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's options."""
    p = new_parser(prog, DESCRIPTION)
    p.add_argument("run_dir", type=Path, help="a benchmark's run folder (runs/<timestamp>)")
    p.add_argument("--markdown", type=Path, default=None, metavar="PAGE",
                   help="the page to publish to (docs/results.md)")
    p.add_argument("--readme", type=Path, default=None, metavar="README",
                   help="also rewrite this file's headline block from the published page "
                        "(needs --markdown)")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    return p


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Read the run, print its table, publish it if asked; returns 0."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    if args.markdown is not None:
        try:
            check_page(args.markdown, "results")
        except ValueError as exc:
            p.error(str(exc))
    if args.readme is not None:
        if args.markdown is None:
            p.error("--readme writes the headline of the page --markdown publishes: give both")
        try:
            headline_span(args.readme.read_text(), args.readme)
        except (OSError, ValueError) as exc:
            p.error(str(exc))
    results_path = args.run_dir / "results.json"
    if not results_path.is_file():
        p.error(f"{results_path} is missing: is {args.run_dir} a benchmark's run folder?")
    try:
        result = json.loads(results_path.read_text())
        table = results_rows(result["scenarios"])
    except (ValueError, KeyError, TypeError) as exc:
        p.error(f"{results_path} is no benchmark's results.json ({type(exc).__name__}: {exc})")
    command_path = args.run_dir / "command.json"
    options = json.loads(command_path.read_text()) if command_path.is_file() else {}
    command = command_line("benchmark", options)
    print(format_table(RESULT_HEADERS, table))
    out = {"run_dir": str(args.run_dir), "records_digest": result.get("records_digest")}
    if args.markdown is not None:
        figure = None
        profile = args.run_dir / "performance_profile.png"
        if profile.is_file():  # beside the page, so that it shows where the page is read
            figure = "results_performance_profile.png"
            atomic_write(args.markdown.parent / figure, profile.read_bytes())
        verdict = verdict_of(result)  # recomputed from the figures: the current rules judge
        if verdict is not None:
            result = {**result, "verdict": verdict}
        out["page"] = str(publish(args.markdown, "results", result, command, figure,
                                  stamped=run_stamp(args.run_dir)))
        print(f"wrote {out['page']}")
        if args.readme is not None:
            out["readme"] = str(write_headline(args.readme, args.markdown))
            print(f"wrote the headline of {out['readme']}")
    if args.json:
        print(json_line(out))
    return 0
