"""The pages of ``docs/``: each rebuilt from the data files that a command wrote under
``docs/data/``, and stamped with that command, the code version and the machine.

No measured figure is typed into a page: a command measures, :func:`publish` writes its result
as ``docs/data/<name>.json`` (the stamp beside it) and rebuilds the page from all its data files;
:func:`render` is a pure function of those files, so that a test can rebuild each page and
compare. The pages and their data:

- ``results.md``: the benchmark (``needle-gym report RUN_DIR --markdown docs/results.md``);
- ``validation.md``: the physics and renderer checks (``needle-gym validate-physics --markdown
  docs/validation.md``, ``needle-gym validate-ultrasound --markdown docs/validation.md``);
- ``baselines.md``: the tuned classical ladder (``needle-gym tune-classical --markdown
  docs/baselines.md``);
- ``surrogate.md``: the surrogate against the image loop (``needle-gym compare-runs IMAGE
  SURROGATE --markdown docs/surrogate.md``, once per split);
- ``reproduction.md``: the paper's figures (``needle-gym timing``, ``tracking-study`` and
  ``evaluate-localizer``, each with ``--markdown docs/reproduction.md``).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from needle_gym.benchmark.comparison import comparison_headers, comparison_rows
from needle_gym.benchmark.report import RESULT_HEADERS, results_rows
from needle_gym.benchmark.verdict import headline_lines
from needle_gym.config import MEDIA
from needle_gym.io import atomic_write, current_command, write_json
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


RUN_STAMP = "stamp.json"  # in a run folder: who measured, taken when the run started
RESUMED = ", resumed at "


def stamp_run(run_dir: str | os.PathLike[str], command: Sequence[str],
              resumed: bool = False) -> dict[str, Any] | None:
    """The stamp of a run folder, written when the run starts (:data:`RUN_STAMP`): a page
    published from the run later names the code that measured it, not the code that published
    it. A resume at another code version adds that version (``A, resumed at B``); a resumed run
    that has no stamp (made before runs kept one) gets none: its start is not known.

    Returns:
        The folder's stamp as it now stands (None for such a run).
    """
    path = Path(run_dir) / RUN_STAMP
    now = stamp(command)
    if not path.is_file():
        if resumed:
            return None
        write_json(path, now)
        return now
    saved = json.loads(path.read_text())
    if now["code_version"] not in saved["code_version"].split(RESUMED):
        saved["code_version"] += RESUMED + now["code_version"]
        write_json(path, saved)
    return saved


def run_stamp(run_dir: str | os.PathLike[str]) -> dict[str, Any] | None:
    """A run folder's :func:`stamp_run` stamp, None for a run made before runs kept one."""
    path = Path(run_dir) / RUN_STAMP
    return json.loads(path.read_text()) if path.is_file() else None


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
            "To publish a run: `needle-gym report RUN_DIR --markdown docs/results.md --readme "
            "README.md`.", ""])
    result = run["result"]
    lines += [_stamp_line(run), ""]
    if result.get("verdict"):
        lines += ["## Verdict", "", *headline_lines(result["verdict"]), "", "## Every agent", ""]
    lines += [f"Agents {', '.join(result['agents'])}; the `{result.get('split', 'tune')}` split, "
              f"block {result['seed']}; backend `{result['backend']}`, records digest "
              f"`{result['records_digest'][:16]}`.", ""]  # fmt: skip
    lines += _table(RESULT_HEADERS, results_rows(result["scenarios"]))
    seeds = [[name, agent, f["training_seeds"],
              " ".join(f"{s['success_rate']:.2f}" for s in f["seeds"].values()),
              f"{f['score_iqm']:.3f} [{f['score_iqm_ci95'][0]:.3f}, {f['score_iqm_ci95'][1]:.3f}]"]
             for name, per in result["scenarios"].items() for agent, f in per.items()
             if f.get("training_seeds")]  # fmt: skip
    if seeds:
        lines += ["", "### Over training seeds", "",
                  "Success of each training seed, and the IQM of the normalised score over all "
                  "of them with its 95 % interval (bootstrapped over seeds, then episodes).", ""]
        lines += _table(("scenario", "agent", "seeds", "success per seed",
                         "score IQM [95% CI]"), seeds)  # fmt: skip
    comparisons = [[name, label, f"{c['probability_of_improvement']:.2f} "
                    f"[{c['probability_of_improvement_ci95'][0]:.2f}, "
                    f"{c['probability_of_improvement_ci95'][1]:.2f}]",
                    f"{c['score_iqm']:.3f}", f"{c['reference_score_iqm']:.3f}"]
                   for name, per in result.get("comparisons", {}).items() if name != "overall"
                   for label, c in per.items()]  # fmt: skip
    if comparisons:
        lines += ["", "### Against the reference", "",
                  "Probability of improvement: the chance that the agent's normalised score beats "
                  "the reference's on the same episode (paired by reset seed; 0.5 is a draw), "
                  "its 95 % interval bootstrapped over the agent's training seeds, then "
                  "episodes. An interval that holds 0.5 is no finding.", ""]  # fmt: skip
        lines += _table(("scenario", "comparison", "PoI [95% CI]", "score IQM",
                         "reference IQM"), comparisons)  # fmt: skip
    if run.get("figure"):
        lines += ["", f"![performance profile]({run['figure']})"]
    return "\n".join(lines) + "\n"


HEADLINE_BEGIN = ("<!-- headline: written by `needle-gym report RUN_DIR --markdown docs/results.md "
                  "--readme README.md` -->")
HEADLINE_END = "<!-- end of headline -->"


def render_headline(data: Mapping[str, Mapping[str, Any]]) -> str:
    """The README's headline block (its markers included), from ``results.md``'s data: the
    verdict of the published run, or why there is none yet."""
    run = data.get("results")
    verdict = run["result"].get("verdict") if run else None
    if verdict is None:
        body = ["No verdict on learned against classical control is published yet: it waits for",
                "a test-split run of the tuned classical ladder and the learned agents over their",
                "training seeds ([docs/results.md](docs/results.md))."]
    else:
        s = run["stamp"]
        body = [*headline_lines(verdict), "",
                f"From `{s['command']}` at `{s['code_version']}` ({s['date']}); every agent, "
                "interval and plot: [docs/results.md](docs/results.md)."]
    return "\n".join([HEADLINE_BEGIN, *body, HEADLINE_END])


def headline_span(text: str, where: str | os.PathLike[str] = "README.md") -> tuple[int, int]:
    """Where the headline block starts in ``text`` and where its end marker starts.

    Raises:
        ValueError: no headline block (its two markers, in order).
    """
    begin, end = text.find(HEADLINE_BEGIN), text.find(HEADLINE_END)
    if begin < 0 or end < begin:
        raise ValueError(f"{where} has no headline block: a line {HEADLINE_BEGIN!r} and, below "
                         f"it, a line {HEADLINE_END!r}")  # fmt: skip
    return begin, end


def write_headline(readme: str | os.PathLike[str], page: str | os.PathLike[str]) -> Path:
    """Rewrite the headline block of ``readme`` from ``page``'s data (``docs/results.md``).

    Raises:
        ValueError: ``readme`` has no headline block (its two markers, in order).
    """
    path = Path(readme)
    text = path.read_text()
    begin, end = headline_span(text, path)
    return atomic_write(path, text[:begin] + headline_for(page) + text[end + len(HEADLINE_END):])


def headline_for(page: str | os.PathLike[str]) -> str:
    """The headline block that ``page``'s data (``docs/results.md``'s) make."""
    data_file = Path(page).parent / DATA / "results.json"
    return render_headline({"results": json.loads(data_file.read_text())}
                           if data_file.is_file() else {})  # fmt: skip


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
                for medium, s in {**{m: r[key][m] for m in MEDIA if m in r[key]},
                                  "misaligned": r[miss]}.items()]  # fmt: skip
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


def render_baselines(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``baselines.md``: the classical ladder's tuned gains and their tune-split scores."""
    lines = ["# Classical baselines, tuned", ""]
    run = data.get("tuning")
    if run is None:
        return "\n".join(lines + ["Not tuned yet: `needle-gym tune-classical --markdown "
                                  "docs/baselines.md`.", ""])  # fmt: skip
    result = run["result"]
    b = result["budget"]
    lines += [_stamp_line(run), "",
              f"Every controller and rule got the same budget on the `{result['split']}` split: "
              f"a seeded {b['sampler']} search of {b['trials']} candidates, each scored on "
              f"{b['episodes_per_scenario']} surrogate-sensing episodes per scenario (block "
              f"{b['search_block']}); the best {b['rescore_top']} re-scored on "
              f"{b['rescore_episodes']} image-loop episodes (block {b['rescore_block']}), the best "
              f"of them kept; the kept one scored on {b['oracle_episodes']} oracle-sensing "
              "episodes. Score: the mean normalised score (0.5 success + 0.5 accuracy). "
              "`best_classical` plays, per scenario, the best image-loop score (**best**); "
              "`upper_bound` the best oracle score (**bound**). Gains in mm, s, N "
              "(`configs/agents/tuned/<target>.yaml`).", ""]  # fmt: skip
    rows = []
    for name, t in result["targets"].items():
        for c, u in t["controllers"].items():
            picks = [w for w, key in (("**best**", "best_classical"), ("**bound**", "upper_bound"))
                     if t[key] == c]  # fmt: skip
            rows.append([name, t["control_mode"], c, u["category"], _value(u["gains"]),
                         f"{u['surrogate_score']:.3f}", f"{u['tune_score']:.3f}",
                         f"{u['tune_success_rate']:.2f}", f"{u['oracle_score']:.3f}",
                         f"{u['oracle_success_rate']:.2f}", " ".join(picks)])  # fmt: skip
    lines += _table(("target", "mode", "controller", "category", "gains", "surrogate score",
                     "image score", "image success", "oracle score", "oracle success", "pick"),
                    rows)  # fmt: skip
    return "\n".join(lines + [""] + _headroom(data.get("headroom"))) + "\n"


def _headroom(run: Mapping[str, Any] | None) -> list[str]:
    lines = ["## Headroom", ""]
    if run is None:
        return lines + ["Not measured yet: `needle-gym headroom RUN_DIR --write --markdown "
                        "docs/baselines.md` on a test-split run of `best_classical,upper_bound`."]
    v = run["result"]
    rule = v["rule"]
    digests = v["records_digest"]
    digests = digests if isinstance(digests, list) else [digests]  # one run, or several
    lines += [_stamp_line(run), "",
              f"A scenario has headroom when `best_classical`'s test success is at most "
              f"{rule['best_classical_at_most']} while `upper_bound`'s (the same ladder with "
              f"oracle sensing) is at least {rule['upper_bound_at_least']}. Measured once on the "
              f"test split (records digest {', '.join(f'`{str(d)[:16]}`' for d in digests)}); "
              "a scenario that "
              "fails it is retired as it is.", ""]  # fmt: skip
    def rate(s: Mapping[str, Any], agent: str) -> str:
        low, high = s[f"{agent}_success_ci95"]
        return f"{s[f'{agent}_success']:.2f} [{low:.2f}, {high:.2f}]"

    rows = [[n, s["best_classical"], rate(s, "best_classical"), s["upper_bound"],
             rate(s, "upper_bound"), s["episodes"], "**headroom**" if s["headroom"] else
             ("reference" if n == "default" else "retired")]
            for n, s in v["scenarios"].items()]  # fmt: skip
    lines += _table(("scenario", "best_classical plays", "success [95% CI]", "upper_bound plays",
                     "success [95% CI]", "episodes", "verdict"), rows)  # fmt: skip
    return lines + ["", f"{len(v['headroom'])} of {len(rows)} scenarios have headroom: "
                        f"{', '.join(v['headroom']) or 'none'}."]


def render_surrogate(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``surrogate.md``: the surrogate sensing against the image loop, on tune and test seeds."""
    lines = ["# The surrogate against the image loop", "",
             "The surrogate is fitted on image-loop frames of `train` seeds. Here the same "
             "episodes run twice, in the image loop and on the surrogate, on seeds it never saw: "
             "the `tune` split and the `test` split. Two figures agree when their 95 % intervals "
             "overlap. The agents: PD (the fit's own trajectories), `explore` (PD plus random "
             "correlated actions: where training goes) and the learned policies.", ""]  # fmt: skip
    for split in ("tune", "test"):
        run = data.get(f"surrogate_{split}")
        lines += [f"## The {split} split", ""]
        if run is None:
            lines += ["Not measured yet: `needle-gym compare-runs IMAGE_RUN SURROGATE_RUN "
                      "--markdown docs/surrogate.md` on two runs of the same episodes.", ""]
            continue
        c = run["result"]
        lines += [_stamp_line(run), ""]
        lines += _table(comparison_headers(c["labels"]), comparison_rows(c))
        lines += [""] + [f"- {figure}: the intervals overlap in {n['agree']} of {n['of']}"
                         for figure, n in c["agree"].items()] + [""]  # fmt: skip
    return "\n".join(lines).rstrip() + "\n"


# page -> (its data files, without .json; the function that writes it from them)
LEARNED_PAGE = "learned_localizer.md"
# the localizers side by side on the learned-localizer page: (column, the data's name for it)
COMPARED = (("Gabor (fast)", "fast"), ("CNN", "cnn"))
SHORT_NAMES = {"fast": "gabor", "cnn": "cnn"}  # tracking-study's and localize's names


def learned_data_name(kind: str, localizer: str = "", angle: bool = True,
                      entry: bool = False) -> str:  # fmt: skip
    """The learned-localizer page's data file for a result: ``frames_plain``,
    ``frames_scanner_look``, ``short_<localizer>[_entry]`` (``entry``: the Gabor localizer's
    short-line option on), ``phantom_<localizer>[_no_angle]``, ``robustness``."""
    if kind == "phantom":
        return f"phantom_{localizer}" + ("" if angle else "_no_angle")
    if kind == "short":
        return f"short_{localizer}" + ("_entry" if entry else "")
    return kind


def _worst(by_medium: Mapping[str, Any] | None, key: str, worst: Callable) -> Any:
    if not by_medium:
        return None
    vals = [m.get(key) for name, m in by_medium.items() if name in MEDIA and isinstance(m, dict)]
    vals = [v for v in vals if v is not None]
    return worst(vals) if vals else None


def _frames_rows(data: Mapping[str, Any], name: str, key: str, what: str) -> list[list[str]]:
    """Worst-medium detection, false positives, tip median and angle error, each localizer."""
    goals = (("detection_rate", min, ">= 0.98", ".3f"), ("false_positive_rate", max, "<= 0.01",
             ".3f"), ("tip_median_mm", max, "<= 0.15 mm", ".3f"),
             ("angle_mae_deg", max, "<= 0.5 deg", ".2f"))  # fmt: skip
    run = data.get(name, {}).get("result", {})
    section = run.get(key, {})
    rows = []
    for figure, worst, goal, spec in goals:
        cells = []
        for _, loc in COMPARED:
            per = section.get(loc) if isinstance(section.get(loc), dict) else None
            if loc == "fast" and per is None:  # fast's figures sit at the top level
                per = section
            cells.append(_fmt(_worst(per, figure, worst), spec))
        rows.append([f"{what}: {figure.replace('_', ' ')} (worst medium)", goal, *cells])
    prefix = f"{'scanner_look_' if 'look' in key else ''}ms_per_frame_"
    speed = []
    for _, loc in COMPARED:  # the CNN on torch, and on onnxruntime where that was measured
        onnx = run.get(f"{prefix}{loc}_onnx")
        speed.append(_fmt(run.get(prefix + loc), ".1f") if onnx is None else
                     f"{_fmt(run.get(prefix + loc), '.1f')} (torch), {onnx:.1f} (onnxruntime)")
    how = run.get("timing", "the mean of the accuracy pass, between renders")
    rows.append([f"{what}: ms a frame ({how})", "<= 4 ms (one core)", *speed])
    return rows


def _learned_rows(data: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    rows = _frames_rows(data, "frames_scanner_look", "scanner_look", "scanner look")
    rows += _frames_rows(data, "frames_plain", "by_medium", "plain frames")
    for angle, label in ((True, "with the angle"), (False, "without the angle")):
        cells = []
        for _, loc in COMPARED:
            r = data.get(learned_data_name("phantom", SHORT_NAMES[loc], angle), {}).get("result")
            cells.append("-" if r is None else f"{r['detected']}/{r['total']}, median "
                         f"{_fmt(r.get('tip_error_px_median'), '.2f')} px")  # fmt: skip
        rows.append([f"real phantom, {label}", "25/25, median <= 3 px", *cells])
    for band, label in ((None, "frames with >= 2 mm of shaft"), (1, "2-5 mm of shaft")):
        cells = []
        for _, loc in COMPARED:
            cell = _short_cell(data, learned_data_name("short", SHORT_NAMES[loc]), band)
            if loc == "fast" and learned_data_name("short", "gabor", entry=True) in data:
                entry = _short_cell(data, learned_data_name("short", "gabor", entry=True), band)
                cell += f"; {entry} with `entry_min_length_mm`"
            cells.append(cell)
        rows.append([f"short needles: {label} detected", ">= 0.9", *cells])
    return rows


def _short_cell(data: Mapping[str, Mapping[str, Any]], name: str, band: int | None) -> str:
    """A short-needle detection rate, with the detections far off the true tip when any."""
    det = data.get(name, {}).get("result", {}).get("detection_by_visible_length")
    if det is None:
        return "-"
    row = det["at_least_2mm"] if band is None else det["bands"][band]
    far = row.get("off_by_2mm")
    return _fmt(row["detection_rate"], ".2f") + (f" ({far} > 2 mm off)" if far else "")


def _breaking_rows(run: Mapping[str, Any]) -> list[list[str]]:
    r = run["result"]
    rows = []
    for axis, entry in r["axes"].items():
        points = r["breaking_points"].get(axis, {})
        if not entry.get("imaging", True):
            continue
        rows.append([axis, *(_fmt(points.get(loc)) for _, loc in COMPARED)])
    return rows


def render_learned_localizer(data: Mapping[str, Mapping[str, Any]]) -> str:
    """``learned_localizer.md``: the CNN beside the Gabor localizer on the same work."""
    lines = ["# A learned localizer beside the paper's", "",
             "The CNN localizer (`cnn`, [localizers.md](localizers.md#the-cnn-localizer-cnn)) "
             "and the paper's Gabor localizer in its fast mode (`fast`, the env's default), on "
             "the same frames, the same real phantom and the same closed-loop sweep. Worst "
             "medium: the lowest detection rate, the highest of the other figures over the five "
             "media. Each figure's stamp names the command that measured it.", ""]  # fmt: skip
    lines += _table(("figure", "goal", *(c for c, _ in COMPARED)), _learned_rows(data))
    lines.append("")
    commands = (
        ("frames_scanner_look", "needle-gym evaluate-localizer --localizers fast,cnn "
         "--scanner-look --split test --markdown docs/learned_localizer.md"),
        ("frames_plain", "needle-gym evaluate-localizer --localizers fast,cnn --split test "
         "--markdown docs/learned_localizer.md"),
        ("phantom_cnn", "needle-gym localize <phantom>/images --localizer cnn --ground-truth "
         "<phantom>/ground_truth.csv --markdown docs/learned_localizer.md (--angle 172: with "
         "the angle)"),
        ("short_cnn", "needle-gym tracking-study --sensing image --localizer cnn --split tune "
         "--markdown docs/learned_localizer.md"),
    )  # fmt: skip
    measured = [n for n in sorted(data) if n != "robustness"]
    lines += [f"- {_stamp_line(data[n])} (`{n}`)" for n in measured]
    lines += [f"- Not measured yet (`{n}`): `{c}`." for n, c in commands if n not in data]
    lines += ["", "## In closed loop: where each breaks", ""]
    run = data.get("robustness")
    if run is None:
        lines.append("Not measured yet: `needle-gym robustness --axes <the imaging axes> --levels "
                     "all --localizers oracle,fast,cnn --episodes 20 --split test --markdown "
                     "docs/learned_localizer.md`.")  # fmt: skip
        return "\n".join(lines).rstrip() + "\n"
    lines += [_stamp_line(run), "",
              "The first level of each imaging axis at which PD's success falls below "
              f"{run['result'].get('breaking_success', 0.8)} (\"never\": not within the axis).",
              ""]  # fmt: skip
    lines += _table(("axis", *(c for c, _ in COMPARED)), _breaking_rows(run))
    if run.get("figure"):
        lines += ["", f"![success by level, each localizer]({run['figure']})"]
    return "\n".join(lines).rstrip() + "\n"


PAGES: dict[str, tuple[tuple[str, ...], Callable[[Mapping[str, Mapping[str, Any]]], str]]] = {
    "results.md": (("results",), render_results),
    "validation.md": (("validate_physics", "validate_ultrasound"), render_validation),
    "baselines.md": (("tuning", "headroom"), render_baselines),
    "surrogate.md": (("surrogate_tune", "surrogate_test"), render_surrogate),
    "reproduction.md": (("table1", "tracking_oracle", "tracking_image", "localizer"),
                        render_reproduction),
    LEARNED_PAGE: (("frames_plain", "frames_scanner_look", "phantom_gabor",
                    "phantom_gabor_no_angle", "phantom_cnn", "phantom_cnn_no_angle",
                    "short_gabor", "short_gabor_entry", "short_cnn", "robustness"),
                   render_learned_localizer),
}


def check_page(page: str | os.PathLike[str], name: str) -> None:
    """Raise before any work what :func:`publish` would refuse after it.

    Raises:
        ValueError: ``page`` is none of :data:`PAGES`, or ``name`` none of its data files.
    """
    path = Path(page)
    if path.name not in PAGES or name not in PAGES[path.name][0]:
        known = ", ".join(f"{p} ({', '.join(n)})" for p, (n, _) in PAGES.items())
        raise ValueError(f"{path} with data {name!r}: the pages and their data are {known}")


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
            command: Sequence[str] | None = None, figure: str | None = None,
            stamped: Mapping[str, Any] | None = None) -> Path:  # fmt: skip
    """Write ``result`` as the page's data file ``name`` (stamped), then rebuild the page.

    ``stamped``: the stamp taken before the command wrote anything (its other outputs would
    otherwise make the code version read as modified).

    Raises:
        ValueError: ``page`` is none of :data:`PAGES`, or ``name`` none of its data files.
    """
    path = Path(page)
    check_page(path, name)
    command = list(command) if command is not None else current_command()
    data = {"stamp": dict(stamped) if stamped else stamp(command), "result": result,
            **({"figure": figure} if figure else {})}
    write_json(path.parent / DATA / f"{name}.json", data)
    atomic_write(path, render(path))
    return path
