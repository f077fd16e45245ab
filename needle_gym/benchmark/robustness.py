"""Robustness sweeps: perturbation axes x levels x localizers x trackers x episodes, in closed loop.

    axes = load_axes()                       # configs/robustness/axes.yaml
    result = run_sweep(axes, ["oracle", "fast"], episodes=30, backend="processes")
    result.breaking_points["needle_echo"]["fast"]    # the first level with success < 0.8
    write_sweep(result, new_run_dir("runs"))         # results.json, cells.csv, report.md, plots

An **axis** is one named knob (``speckle``, ``latency``, ...) with levels from mild to failure;
each level is a value (in the axis's unit) and the config overrides that make it, merged over
the sweep's scenario and the axis's common overrides (the file's comments say more). A **cell**
is one axis, level, localizer and tracker: ``episodes`` seeded episodes of the agent (PD by
default) through the benchmark's runner, so that every cell of a sweep has the same reset seeds
(paired comparisons) and every backend gives the same records.

**Localizers** are chosen by name (:func:`localizer_overrides`, ``localizer.name``): ``fast``
and ``faithful`` (the paper's Gabor localizer's two modes), ``hough`` (the classical baseline),
``oracle`` and ``surrogate`` (the sensing modes of that name: no localizer, the oracle makes no
frame), or a plug-in as ``"module:Class"``. **Trackers**
(:data:`~needle_gym.config.TRACKER_MODES`) are ``tracker.mode``: ``gated`` (the default), ``kalman``
(no gate), ``raw`` (the detections themselves). A series is named by its localizer, with
``/<tracker>`` appended for the trackers other than ``gated``.

The **breaking point** of a series is the first level (in the axis's order) at which the success
rate falls below :data:`BREAKING_SUCCESS` (0.8), ``"never"`` when it holds at every level.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from needle_gym.benchmark import robustness_plots as rp
from needle_gym.benchmark.backends import EPISODE_TIMEOUT_S
from needle_gym.benchmark.jobs import (
    EpisodeRecord,
    Job,
    check_agents_build,
    make_jobs,
    records_digest,
)
from needle_gym.benchmark.journal import run_journaled
from needle_gym.benchmark.statistics import bootstrap_ci, wilson_interval
from needle_gym.config import (
    LOCALIZER_NAMES,
    TRACKER_MODES,
    config_dir,
    load_config,
    merge,
    read_yaml,
)
from needle_gym.envs.scenarios import get_scenario
from needle_gym.io import atomic_write, write_csv, write_json

BREAKING_SUCCESS = 0.8
MIN_LEVELS = 5
NEVER = "never"
AXIS_KEYS = ("summary", "unit", "imaging", "overrides", "levels")
# the presets of the command line: which axes and levels, how many episodes, which localizers
PRESETS: dict[str, dict[str, Any]] = {
    # make-run size: every axis at its mild end, its middle and its failure end, 4 episodes
    "quick": {"levels": "ends", "episodes": 4, "localizers": ("oracle", "fast")},
    "full": {"levels": "all", "episodes": 30,
             "localizers": ("oracle", "fast", "faithful", "hough")},
}  # fmt: skip


@dataclass(frozen=True)
class Level:
    """One level of an axis: its value (the axis's unit) and the overrides that make it."""

    value: float
    overrides: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Axis:
    """One perturbation axis: a named knob with levels from mild to failure."""

    name: str
    summary: str
    unit: str
    levels: tuple[Level, ...]
    imaging: bool = False  # acts on the frame only (the oracle, which sees none, is immune)
    overrides: Mapping[str, Any] = field(default_factory=dict)  # common to all its levels

    @property
    def values(self) -> list[float]:
        return [lv.value for lv in self.levels]

    def level_overrides(self, index: int) -> dict[str, Any]:
        """The config overrides of level ``index`` (the axis's common ones, then the level's)."""
        return merge(dict(self.overrides), dict(self.levels[index].overrides))

    def subset(self, indices: Sequence[int]) -> Axis:
        """The axis with only these levels (in this order)."""
        return Axis(self.name, self.summary, self.unit, tuple(self.levels[i] for i in indices),
                    self.imaging, self.overrides)  # fmt: skip


def axes_path() -> Path:
    """The shipped axes file."""
    return config_dir() / "robustness" / "axes.yaml"


def load_axes(path: str | Path | None = None) -> tuple[str, dict[str, Axis]]:
    """The sweep's scenario and its axes, from ``path`` (default: the shipped file).

    Every level is checked: the scenario's overrides, the axis's and the level's must build a
    valid config (a bad key fails here, naming the axis and the level).

    Raises:
        ValueError: a malformed file, fewer than :data:`MIN_LEVELS` levels, or a bad override.
    """
    path = Path(path) if path is not None else axes_path()
    data = read_yaml(path)
    scenario = str(data.get("scenario", "default"))
    base = get_scenario(scenario).overrides
    axes: dict[str, Axis] = {}
    for name, spec in (data.get("axes") or {}).items():
        if not isinstance(spec, Mapping):
            raise ValueError(f"{path}: axis {name!r} must be a mapping")
        unknown = sorted(set(spec) - set(AXIS_KEYS))
        if unknown:
            raise ValueError(f"{path}: axis {name!r}: unknown key {unknown[0]!r}; allowed: "
                             f"{', '.join(AXIS_KEYS)}")  # fmt: skip
        levels = tuple(Level(float(lv["value"]), dict(lv.get("overrides") or {}))
                       for lv in spec.get("levels") or [])  # fmt: skip
        if len(levels) < MIN_LEVELS:
            raise ValueError(f"{path}: axis {name!r} has {len(levels)} levels; at least "
                             f"{MIN_LEVELS} (mild to failure)")  # fmt: skip
        axis = Axis(
            str(name),
            str(spec.get("summary", "")),
            str(spec.get("unit", "")),
            levels,
            bool(spec.get("imaging", False)),
            dict(spec.get("overrides") or {}),
        )
        for i, lv in enumerate(levels):
            try:
                load_config(**merge(dict(base), axis.level_overrides(i)))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"{path}: axis {name!r} level {lv.value:g}: {exc}") from None
        axes[axis.name] = axis
    if not axes:
        raise ValueError(f"{path}: no axes")
    return scenario, axes


def localizer_overrides(name: str) -> dict[str, Any]:
    """The config overrides that select localizer ``name``: ``localizer.name`` (see
    :mod:`needle_gym.localization.plugins`), a built-in name or a plug-in's ``"module:Class"``.

    Raises:
        ValueError: an unknown name.
    """
    module, sep, attr = name.partition(":")
    if name in LOCALIZER_NAMES or (sep and module and attr):
        return {"localizer": {"name": name}}
    raise ValueError(
        f"localizer {name!r}: expected one of {', '.join(LOCALIZER_NAMES)} or 'module:Class'"
    )


def tracker_overrides(mode: str) -> dict[str, Any]:
    """The config overrides of tracker ``mode`` (``gated``, ``kalman``, ``raw``)."""
    if mode not in TRACKER_MODES:
        raise ValueError(f"tracker {mode!r}: expected one of {', '.join(TRACKER_MODES)}")
    return {"tracker": {"mode": mode}}


def series_name(localizer: str, tracker: str = "gated") -> str:
    """The name of a localizer's series: ``fast``, or ``fast/raw`` for another tracker."""
    return localizer if tracker == "gated" else f"{localizer}/{tracker}"


def preset_levels(axis: Axis, which: str) -> list[int]:
    """The level indices of a preset: ``all``, or ``ends`` (first, middle, last)."""
    n = len(axis.levels)
    if which == "all":
        return list(range(n))
    if which == "ends":
        return sorted({0, n // 2, n - 1})
    raise ValueError(f"levels={which!r}: expected 'all' or 'ends'")


def breaking_point(
    values: Sequence[float], success: Sequence[float | None], threshold: float = BREAKING_SUCCESS
) -> float | str:
    """The first level value whose success rate is below ``threshold``; ``"never"`` if none.

    A level without episodes (None) neither breaks nor holds: it is skipped.
    """  # fmt: skip
    for value, rate in zip(values, success, strict=True):
        if rate is not None and rate < threshold:
            return value
    return NEVER


def _breaking_index(values: Sequence[float], point: float | str) -> float:
    return float("inf") if point == NEVER else float(list(values).index(point))


# ----------------------------------------------------------------------------- one cell


CELL_FIGURES = ("success_rate", "success_ci95", "final_error_mm_median", "final_error_mm_ci95",
                "tracking_rmse_mm_median", "detection_rate_mean", "gate_rejections_mean",
                "episodes", "errors")  # fmt: skip


def summarize_cell(records: Sequence[EpisodeRecord], seed: int = 0) -> dict[str, Any]:
    """:data:`CELL_FIGURES` of one cell's records (episodes that raised are left out)."""
    valid = [r for r in records if not r.error]
    out: dict[str, Any] = {**dict.fromkeys(CELL_FIGURES), "episodes": len(valid),
                           "errors": len(records) - len(valid)}  # fmt: skip
    if not valid:
        return out
    wins = sum(r.success for r in valid)
    final = np.array([r.final_error_mm for r in valid], float)
    final = final[np.isfinite(final)]
    rmse = np.array([r.tracking_rmse_mm for r in valid], float)
    rmse = rmse[np.isfinite(rmse)]
    out.update({
        "success_rate": wins / len(valid),
        "success_ci95": list(wilson_interval(wins, len(valid))),
        "final_error_mm_median": float(np.median(final)) if final.size else None,
        "final_error_mm_ci95": list(bootstrap_ci(final, np.median, seed=seed)) if final.size
        else None,
        "tracking_rmse_mm_median": float(np.median(rmse)) if rmse.size else None,
        "detection_rate_mean": float(np.mean([r.detection_rate for r in valid])),
        "gate_rejections_mean": float(np.mean([r.gate_rejections for r in valid])),
    })  # fmt: skip
    return out


# ----------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class Cell:
    """One cell of the sweep: an axis's level under one localizer and one tracker."""

    axis: str
    level: int  # index into the axis's levels
    localizer: str
    tracker: str = "gated"

    @property
    def series(self) -> str:
        return series_name(self.localizer, self.tracker)


@dataclass
class SweepResult:
    """What a sweep ran and what it measured."""

    scenario: str
    axes: dict[str, Axis]
    localizers: list[str]
    trackers: list[str]
    episodes: int
    seed: int
    backend: str
    agent: str
    cells: list[Cell]
    records: list[list[EpisodeRecord]]  # per cell, in episode order
    wall_s: float
    workers: int | None = None
    figures: list[dict[str, Any]] = field(default_factory=list)  # per cell
    preset: str | None = None
    resumed: int = 0  # distinct episodes taken from the journal of an earlier, stopped run
    distinct: int = 0  # distinct episodes (cells that are the same episodes share them)
    split: str = "tune"  # the seed stream

    @property
    def series(self) -> list[str]:
        return list(dict.fromkeys(c.series for c in self.cells))

    def table(self) -> dict[str, dict[str, Any]]:
        """``axes.<axis>``: levels, unit, and per series the figures as lists, one per level."""
        out: dict[str, dict[str, Any]] = {}
        for name, axis in self.axes.items():
            entry: dict[str, Any] = {
                "levels": axis.values,
                "unit": axis.unit,
                "imaging": axis.imaging,
                "summary": axis.summary,
            }
            for series in self.series:
                per_level = [self._figures(name, i, series) for i in range(len(axis.levels))]
                entry[series] = {k: [f.get(k) for f in per_level] for k in CELL_FIGURES}
            out[name] = entry
        return out

    def _figures(self, axis: str, level: int, series: str) -> dict[str, Any]:
        for cell, figures in zip(self.cells, self.figures, strict=True):
            if cell.axis == axis and cell.level == level and cell.series == series:
                return figures
        return {}

    @property
    def breaking_points(self) -> dict[str, dict[str, float | str]]:
        """``<axis>.<series>``: the first level value with success below 0.8, or "never"."""
        table = self.table()
        return {name: {s: breaking_point(entry["levels"], entry[s]["success_rate"])
                       for s in self.series} for name, entry in table.items()}  # fmt: skip

    def sanity(self) -> list[str]:
        """Imaging axes on which the oracle breaks before an image-based localizer."""
        problems = []
        points = self.breaking_points
        for name, axis in self.axes.items():
            if not axis.imaging:
                continue
            for tracker in self.trackers:
                oracle = series_name("oracle", tracker)
                if oracle not in points[name]:
                    continue
                at = _breaking_index(axis.values, points[name][oracle])
                for s, point in points[name].items():
                    loc = s.split("/")[0]
                    if s.endswith(f"/{tracker}") or (tracker == "gated" and "/" not in s):
                        if loc not in ("oracle", "surrogate") and \
                                at < _breaking_index(axis.values, point):  # fmt: skip
                            problems.append(f"{name}: {oracle} breaks at {points[name][oracle]}, "
                                            f"before {s} ({point})")  # fmt: skip
        return problems

    def to_json(self) -> dict[str, Any]:
        """The results.json object (and the command's ``--json`` line)."""
        flat = [r for rs in self.records for r in rs]
        return {
            "axes": self.table(),
            "breaking_points": self.breaking_points,
            "breaking_success": BREAKING_SUCCESS,
            "sanity_oracle_first": self.sanity(),
            "scenario": self.scenario,
            "localizers": self.localizers,
            "trackers": self.trackers,
            "agent": self.agent,
            "episodes": self.episodes,
            "seed": self.seed,
            "split": self.split,
            "backend": self.backend,
            "workers": self.workers,
            "preset": self.preset,
            "cells": len(self.cells),
            "episodes_run": len(flat),
            "records_digest": records_digest(flat),
            "errors": [
                {"cell": _cell_label(c), "seed": r.seed, "error": r.error}
                for c, rs in zip(self.cells, self.records, strict=True)
                for r in rs
                if r.error
            ],  # fmt: skip
            "wall_s": self.wall_s,
            "episodes_resumed": self.resumed,
            "episodes_distinct": self.distinct,
        }


def _cell_label(cell: Cell) -> str:
    return f"{cell.axis}[{cell.level}] {cell.series}"


def sweep_jobs(
    scenario: str,
    axes: Mapping[str, Axis],
    cells: Sequence[Cell],
    episodes: int,
    seed: int = 0,
    agent: str = "pd",
    split: str = "tune",
) -> list[Job]:
    """The runner's jobs of every cell, cell after cell (each ``episodes`` seeded episodes)."""
    sc = get_scenario(scenario)
    jobs = []
    for cell in cells:
        overrides = merge(
            axes[cell.axis].level_overrides(cell.level),
            localizer_overrides(cell.localizer),
            tracker_overrides(cell.tracker),
        )
        jobs += make_jobs(agent, sc, episodes, seed, env_overrides=overrides, split=split)
    return jobs


def run_sweep(
    axes: Mapping[str, Axis],
    localizers: Sequence[str],
    trackers: Sequence[str] = ("gated",),
    episodes: int = 30,
    seed: int = 0,
    backend: str = "processes",
    *,
    scenario: str = "default",
    agent: str = "pd",
    workers: int | None = None,
    ray_address: str | None = None,
    progress: bool = True,
    preset: str | None = None,
    journal: str | Path | None = None,
    split: str = "tune",
    episode_timeout_s: float | None = EPISODE_TIMEOUT_S,
) -> SweepResult:
    """Run every axis's levels under every localizer and tracker (all episodes in one pool).

    Args:
        axes: The axes (from :func:`load_axes`, possibly with fewer levels: :meth:`Axis.subset`).
        localizers: Names (see :func:`localizer_overrides`).
        trackers: Tracker modes (``gated``, ``kalman``, ``raw``).
        episodes: Episodes per cell (the same reset seeds in every cell).
        seed: The sweep's benchmark seed.
        backend: ``serial``, ``processes`` or ``ray``.
        scenario: The scenario under the axes.
        agent: The agent's name (see :func:`~needle_gym.registry.make_agent`).
        workers: Processes or Ray CPUs (None: one per core).
        ray_address: Join this Ray cluster.
        progress: A progress bar over all episodes.
        preset: The preset's name, for the record.
        journal: A :class:`EpisodeJournal` file: every finished episode is appended to it, and the
            episodes already in it are not run again (resuming a stopped sweep).
        episode_timeout_s: Wall-clock seconds after which a stuck episode is recorded as timed
            out and its worker replaced (``processes``, ``ray``; None: no limit).
        split: The seed stream (``tune`` unless the sweep is a reported one, ``test``).
    """

    if not localizers or not trackers:
        raise ValueError("give at least one localizer and one tracker")
    for name in localizers:
        localizer_overrides(name)  # an unknown name fails before any work
    for mode in trackers:
        tracker_overrides(mode)
    cells = [Cell(a, i, loc, tr) for a, axis in axes.items() for i in range(len(axis.levels))
             for tr in trackers for loc in localizers]  # fmt: skip
    jobs = sweep_jobs(scenario, axes, cells, episodes, seed, agent, split)
    check_agents_build([(get_scenario(scenario), agent)])
    # each distinct episode runs once: cells that are the same episodes (every axis's mild
    # level is the scenario itself) share them, and the journal's are not run again
    run = run_journaled(jobs, backend, journal, workers=workers, ray_address=ray_address,
                        progress=progress, episode_timeout_s=episode_timeout_s)  # fmt: skip
    records, wall, resumed, keys = run.records, run.wall_s, run.resumed, run.keys
    per_cell = [records[k * episodes : (k + 1) * episodes] for k in range(len(cells))]
    result = SweepResult(
        scenario,
        dict(axes),
        list(localizers),
        list(trackers),
        episodes,
        seed,
        backend,
        agent,
        cells,
        per_cell,
        wall,
        workers,
        preset=preset,
        resumed=resumed,
        distinct=len(set(keys)),
        split=split,
    )
    result.figures = [summarize_cell(rs, seed) for rs in per_cell]
    return result


# ----------------------------------------------------------------------------- the folder


def cell_rows(result: SweepResult) -> list[dict[str, Any]]:
    """cells.csv: one row per cell."""
    rows = []
    for cell, f in zip(result.cells, result.figures, strict=True):
        axis = result.axes[cell.axis]
        lo, hi = f["success_ci95"] or (None, None)
        elo, ehi = f["final_error_mm_ci95"] or (None, None)
        rows.append({"axis": cell.axis, "level_index": cell.level,
                     "level": axis.levels[cell.level].value, "unit": axis.unit,
                     "localizer": cell.localizer, "tracker": cell.tracker,
                     "success_rate": f["success_rate"], "success_ci95_low": lo,
                     "success_ci95_high": hi, "final_error_mm_median": f["final_error_mm_median"],
                     "final_error_mm_ci95_low": elo, "final_error_mm_ci95_high": ehi,
                     "tracking_rmse_mm_median": f["tracking_rmse_mm_median"],
                     "detection_rate_mean": f["detection_rate_mean"],
                     "gate_rejections_mean": f["gate_rejections_mean"],
                     "episodes": f["episodes"], "errors": f["errors"]})  # fmt: skip
    return rows


def record_rows(result: SweepResult) -> list[dict[str, Any]]:
    """records.csv: one row per episode, with its cell."""
    from dataclasses import asdict

    return [{"axis": c.axis, "level": result.axes[c.axis].levels[c.level].value,
             "localizer": c.localizer, "tracker": c.tracker, **asdict(r)}
            for c, rs in zip(result.cells, result.records, strict=True) for r in rs]  # fmt: skip


def _fmt(v: Any) -> str:
    return "-" if v is None else v if isinstance(v, str) else f"{v:g}"


def breaking_rows(result: SweepResult) -> list[list[str]]:
    """The breaking-point table: one row per axis, one column per series."""
    points = result.breaking_points
    return [[name, result.axes[name].unit, *(_fmt(points[name][s]) for s in result.series)]
            for name in result.axes]  # fmt: skip


def breaking_headers(result: SweepResult) -> list[str]:
    return ["axis", "unit", *result.series]


def report_markdown(result: SweepResult) -> str:
    """The run folder's report.md."""
    headers = breaking_headers(result)
    lines = [f"# Robustness sweep: {len(result.axes)} axes, {', '.join(result.series)}", "",
             f"Agent `{result.agent}` in scenario `{result.scenario}`, {result.episodes} episodes "
             f"per cell, {len(result.cells)} cells, backend `{result.backend}`, the "
             f"`{result.split}` split's block {result.seed}, wall time {result.wall_s:.0f} s"
             + (f", preset `{result.preset}`" if result.preset else "") + ".", "",
             f"## Breaking points (first level with success < {BREAKING_SUCCESS}; never: it "
             "holds at every level)", "",
             "| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]  # fmt: skip
    lines += ["| " + " | ".join(row) + " |" for row in breaking_rows(result)]
    problems = result.sanity()
    lines += [
        "",
        "Sanity (the oracle never breaks before an image-based localizer on the "
        "imaging axes): " + ("holds." if not problems else "; ".join(problems)),
    ]
    lines += ["", "## Cells", "", "| axis | level | series | success [95% CI] | final error mm "
              "median | tracking RMS mm | detection rate | gate rejections | episodes |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for cell, f in zip(result.cells, result.figures, strict=True):
        ci = f["success_ci95"]
        rate = "-" if f["success_rate"] is None else \
            f"{f['success_rate']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"  # fmt: skip
        num = [("-" if f[k] is None else f"{f[k]:.2f}") for k in
               ("final_error_mm_median", "tracking_rmse_mm_median", "detection_rate_mean",
                "gate_rejections_mean")]  # fmt: skip
        value = result.axes[cell.axis].levels[cell.level].value
        lines.append(f"| {cell.axis} | {value:g} | {cell.series} | {rate} | " + " | ".join(num)
                     + f" | {f['episodes']}" + (f" ({f['errors']} errors)" if f["errors"] else "")
                     + " |")  # fmt: skip
    lines += ["", "## Axes", ""]
    lines += [
        f"- **{a.name}** ({a.unit}{', imaging' if a.imaging else ''}): {a.summary}; "
        f"levels {', '.join(f'{v:g}' for v in a.values)}"
        for a in result.axes.values()
    ]
    lines += [
        "",
        "Figures: success_vs_level.png (Wilson 95 % bands), final_error_vs_level.png; "
        "cells.csv (one row per cell), records.csv (one row per episode), results.json.",
    ]
    return "\n".join(lines) + "\n"


def write_sweep(result: SweepResult, out: Path, plots: bool = True) -> Path:
    """Write results.json, cells.csv, records.csv, report.md and the plots into ``out``."""

    out = Path(out)
    write_json(out / "results.json", result.to_json())
    write_csv(out / "cells.csv", cell_rows(result))
    write_csv(out / "records.csv", record_rows(result))
    if plots:

        table = result.table()
        rp.plot_success_vs_level(table, result.series, out / "success_vs_level.png")
        rp.plot_error_vs_level(table, result.series, out / "final_error_vs_level.png")
    atomic_write(out / "report.md", report_markdown(result))
    return out
