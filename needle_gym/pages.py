"""The pages of ``docs/``: each rebuilt from the data files that a command wrote under
``docs/data/``, and stamped with that command, the code version and the machine.

No measured figure is typed into a page: a command measures, :func:`publish` writes its result
as ``docs/data/<name>.json`` (the stamp beside it) and rebuilds the page from all its data files;
:func:`render` is a pure function of those files, so that a test can rebuild each page and
compare. The pages and their data:

- ``results.md``: the benchmark (``needle-gym report RUN_DIR --markdown docs/results.md``);
- ``validation.md``: the physics and renderer checks (``needle-gym validate-physics --markdown
  docs/validation.md``, ``needle-gym validate-ultrasound --markdown docs/validation.md``);
- ``reproduction.md``: the paper's figures (``needle-gym timing``, ``tracking-study`` and
  ``evaluate-localizer``, each with ``--markdown docs/reproduction.md``).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from needle_gym.benchmark.report import RESULT_HEADERS, results_rows
from needle_gym.io import atomic_write, write_json
from needle_gym.validation.coupled import LIMITS, verdict

ROOT = Path(__file__).resolve().parent.parent
DATA = "data"


CODE = ("needle_gym", "agents", "configs", "models", "pyproject.toml")  # what a version names


def code_version(root: Path = ROOT) -> str:
    """``git describe`` of the checkout, ``-dirty`` when its code (:data:`CODE`, not the docs a
    measurement writes) differs from that commit."""

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=root, text=True, capture_output=True,
                              timeout=10, check=True).stdout.strip()  # fmt: skip

    try:
        changed = git("status", "--porcelain", "--untracked-files=no", "--", *CODE)
        return git("describe", "--always") + ("-dirty" if changed else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown (not a git checkout)"


def stamp(command: Sequence[str]) -> dict[str, Any]:
    """Who measured: the command line, the code version, the machine, when."""
    version = code_version()
    return {
        "command": " ".join(command),
        "code_version": version,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} "
                   f"{platform.release()}, Python {platform.python_version()}",
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }


def _stamp_line(data: Mapping[str, Any]) -> str:
    s = data["stamp"]
    return (f"*Measured by `{s['command']}` at code version `{s['code_version']}` on "
            f"{s['machine']}, {s['date']}.*")


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    return ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers),
            *("| " + " | ".join(str(c) for c in row) + " |" for row in rows)]  # fmt: skip


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_value(x)}" for k, x in v.items())
    if isinstance(v, list):
        return " ".join(_value(x) for x in v)
    return str(v)


def render_results(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``results.md``: the published benchmark run, or why there is none yet."""
    lines = ["# Benchmark results", ""]
    run = data.get("results")
    if run is None:
        return "\n".join(lines + [
            "No benchmark run is published yet. The headline waits for the fair benchmark: every",
            "classical controller tuned by the same budget on tuning seeds, learned agents over",
            "several training seeds, and the reported episodes on test seeds that no screen or",
            "tuning touched. Until then this page publishes no verdict on learned against",
            "classical control.", "",
            "To publish a run: `needle-gym report RUN_DIR --markdown docs/results.md`.", ""])
    result = run["result"]
    lines += [_stamp_line(run), "",
              f"Agents {', '.join(result['agents'])}; seed {result['seed']}, backend "
              f"`{result['backend']}`, records digest `{result['records_digest'][:16]}`.", ""]
    lines += _table(RESULT_HEADERS, results_rows(result["scenarios"]))
    return "\n".join(lines) + "\n"


def render_validation(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``validation.md``: the physics against analytic answers, the renderer against its physics."""
    lines = ["# Validation", ""]
    physics = data.get("validate_physics")
    lines += ["## Tissue FEM and needle model against analytic solutions", ""]
    if physics is None:
        lines += ["Not measured yet: `needle-gym validate-physics --markdown docs/validation.md`."]
    else:
        rows = [(k, _value(v), "" if LIMITS[k][1] is None else f"{LIMITS[k][0]} {LIMITS[k][1]}",
                 verdict(k, v)) for k, v in physics["result"].items()]  # fmt: skip
        lines += [_stamp_line(physics), "", *_table(("check", "value", "limit", "result"), rows)]
    ultrasound = data.get("validate_ultrasound")
    lines += ["", "## B-mode renderer against its physics", ""]
    if ultrasound is None:
        lines += ["Not measured yet: `needle-gym validate-ultrasound --markdown "
                  "docs/validation.md`."]  # fmt: skip
    else:
        rows = [(k, _value(v)) for k, v in ultrasound["result"].items()]
        lines += [_stamp_line(ultrasound), "", *_table(("check", "value"), rows)]
    return "\n".join(lines) + "\n"


def _fmt(v: Any, spec: str = ".3g") -> str:
    return "-" if v is None else format(v, spec) if isinstance(v, float) else str(v)


def _table1(run: Mapping[str, Any]) -> list[str]:
    r = run["result"]
    modes = [m for m in ("fast", "faithful") if m in r]
    rows = [(m, _fmt(r[m]["sequential_ms_per_frame"], ".2f"),
             _fmt(r[m]["best_executor_ms_per_frame"], ".2f"), r[m]["executor"],
             _fmt(r[m]["reduction_pct"], ".1f"), _fmt(r[m]["best_executor_fps"], ".0f"))
            for m in modes]  # fmt: skip
    rows.append(("the paper (C++/OpenCV, Xeon E5-2620)", "35.01 ± 3.04", "13.28 ± 3.30",
                 "bin packing, 4 bins", "56", "-"))  # fmt: skip
    steps = {m: {s["name"]: s for s in r[m]["steps"]} for m in modes}
    names = list(steps[modes[0]]) if modes else []
    step_rows = [(n, *(f"{steps[m][n]['mean_ms']:.3f} ± {steps[m][n]['std_ms']:.3f} "
                       f"(P{steps[m][n]['bin']})" for m in modes)) for n in names]  # fmt: skip
    return [_stamp_line(run), "",
            *_table(("localizer", "sequential ms/frame", "best executor ms/frame", "executor",
                     "reduction %", "frames/s"), rows), "",
            f"Pipelined results identical to sequential ones: {r['identical_outputs']}. The "
            "twelve steps, mean ± std ms (bin):", "",
            *_table(("step", *modes), step_rows)]  # fmt: skip


def _tracking(run: Mapping[str, Any]) -> list[str]:
    r = run["result"]
    m = r["measurement"]
    rows = [("frames / runs", f"{r['frames']} / {r['runs']}"),
            ("Kalman RMS per run, held out (mm)",
             f"{r['run_rmse_min_mm']:.2f}-{r['run_rmse_max_mm']:.2f}"),
            ("Kalman RMS, all frames (mm)", _fmt(r["rmse_mm"], ".3f")),
            ("raw measurement RMS, frames with one (mm)",
             _fmt(r["raw_measurement_rmse_mm_detected"], ".3f")),
            ("raw measurement RMS, all frames, last one held (mm)",
             _fmt(r["raw_measurement_rmse_mm_all_frames"], ".3f")),
            ("frames with a measurement", _fmt(m["detected_fraction"], ".2f")),
            (f"tuned Q ({r['q_name']}) / R ({r['r_name']})",
             f"{r['best_q']:.3g} / {r['best_r']:.3g}"),
            ("the paper's Kalman RMS per run (mm)",
             f"{r['paper_run_rmse_range_mm'][0]}-{r['paper_run_rmse_range_mm'][1]}"),
            ("per-run range overlaps the paper's", r["overlaps_paper_range"])]  # fmt: skip
    models = [(name, f"{s['best_q']:.3g} ({s['q_name']})", f"{s['best_r']:.3g}",
               _fmt(s["rmse_mm"], ".3f"), f"{s['run_rmse_min_mm']:.2f}-{s['run_rmse_max_mm']:.2f}",
               _fmt(s["rmse_mm_detected"], ".3f"), _fmt(s.get("rmse_mm_undetected"), ".3f"))
              for name, s in r["models"].items()]  # fmt: skip
    missed = (f" (no measurement on {m['undetected_fraction_insert']:.0%} of the insertion's "
              f"frames, {m['undetected_fraction_retract']:.0%} of the retraction's)"
              if "undetected_fraction_insert" in m else "")  # fmt: skip
    return [_stamp_line(run), "", *_table(("figure", "value"), rows), "",
            "The figures above are those of the paper's constant-velocity model. Each state "
            f"model, tuned on the runs and held out per run{missed}:", "",
            *_table(("model", "Q", "R (mm)", "RMS mm", "per run mm", "frames with a "
                     "measurement mm", "frames without mm"), models)]  # fmt: skip


def _localizer(run: Mapping[str, Any]) -> list[str]:
    r = run["result"]
    lines = [_stamp_line(run), ""]
    for label, key, miss in (("fast", "by_medium", "misaligned"),
                             ("faithful", "faithful_by_medium", "faithful_misaligned")):
        if key not in r:
            continue
        rows = [(medium, s["frames"], _fmt(s["detection_rate"], ".3f"),
                 _fmt(s["false_positive_rate"], ".3f"), _fmt(s["tip_median_mm"], ".3f"),
                 _fmt(s["tip_p95_mm"], ".3f"), _fmt(s["angle_mae_deg"], ".2f"))
                for medium, s in {**r[key], "misaligned": r[miss]}.items()]  # fmt: skip
        lines += [f"The `{label}` localizer, {_fmt(r.get(f'ms_per_frame_{label}'), '.1f')} ms a "
                  "frame:", "",
                  *_table(("frames", "n", "detection", "false positives", "tip median mm",
                           "tip p95 mm", "angle MAE deg"), rows), ""]  # fmt: skip
    return lines


def render_reproduction(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``reproduction.md``: the paper's figures measured here, beside the paper's own."""
    sections = (
        ("table1", "Table I: step times and bin packing", _table1,
         "needle-gym timing --markdown docs/reproduction.md"),
        ("tracking_oracle", "Kalman tracking, the paper's protocol, tip noise model", _tracking,
         "needle-gym tracking-study --sensing oracle --markdown docs/reproduction.md"),
        ("tracking_image", "Kalman tracking, the paper's protocol, the image localizer",
         _tracking, "needle-gym tracking-study --sensing image --markdown docs/reproduction.md"),
        ("localizer", "The localizer on rendered frames", _localizer,
         "needle-gym evaluate-localizer --markdown docs/reproduction.md"),
    )  # fmt: skip
    lines = ["# The paper's results, measured here", "",
             "What [docs/paper.md](paper.md) describes, measured by the command in each stamp. "
             "With the tip noise model the tracking study adds the paper's 1.17 mm bench error "
             "to the true tip and tunes the filter against the truth: that the filter beats the "
             "raw measurement there holds by construction, and a per-run range that overlaps "
             "the paper's is not a reproduction of it. The image-fed study is the measurement.",
             ""]  # fmt: skip
    for name, title, build, command in sections:
        lines += [f"## {title}", ""]
        lines += build(data[name]) if name in data else [f"Not measured yet: `{command}`."]
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


# page -> (its data files, without .json; the function that writes it from them)
PAGES: dict[str, tuple[tuple[str, ...], Callable[[Mapping[str, Mapping[str, Any]]], str]]] = {
    "results.md": (("results",), render_results),
    "validation.md": (("validate_physics", "validate_ultrasound"), render_validation),
    "reproduction.md": (("table1", "tracking_oracle", "tracking_image", "localizer"),
                        render_reproduction),
}


def render(page: str | os.PathLike[str]) -> str:
    """The page at ``page`` (``docs/results.md``, ...) as its data files make it.

    Raises:
        ValueError: ``page`` is none of :data:`PAGES`.
    """
    path = Path(page)
    if path.name not in PAGES:
        raise ValueError(f"{path}: no such page; the pages are {', '.join(PAGES)}")
    names, build = PAGES[path.name]
    folder = path.parent / DATA
    data = {n: json.loads((folder / f"{n}.json").read_text()) for n in names
            if (folder / f"{n}.json").is_file()}  # fmt: skip
    return build(data)


def publish(page: str | os.PathLike[str], name: str, result: Mapping[str, Any],
            command: Sequence[str] | None = None) -> Path:  # fmt: skip
    """Write ``result`` as the page's data file ``name`` (stamped), then rebuild the page.

    Raises:
        ValueError: ``page`` is none of :data:`PAGES`, or ``name`` none of its data files.
    """
    path = Path(page)
    if path.name not in PAGES or name not in PAGES[path.name][0]:
        known = ", ".join(f"{p} ({', '.join(n)})" for p, (n, _) in PAGES.items())
        raise ValueError(f"{path} with data {name!r}: the pages and their data are {known}")
    command = list(command) if command is not None else ["needle-gym", *sys.argv[1:]]
    write_json(path.parent / DATA / f"{name}.json", {"stamp": stamp(command), "result": result})
    atomic_write(path, render(path))
    return path
