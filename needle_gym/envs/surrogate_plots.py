"""The surrogate fit's figure: measured against modelled, for a person to judge the fit."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym.envs.surrogate_fit import (
    ANGLE_BINS_DEG,
    GAP_BINS_MM,
    LENGTH_BINS_MM,
    OUTLIER_MM,
    QUANTILE_LEVELS,
    bins_of,
    target_axes,
)
from needle_gym.io import atomic_savefig


def stationary_detection(p_hit: float, p_miss: float) -> float:
    """The long-run detection rate of the two-state chain (after a hit, after a miss)."""
    return p_miss / (1.0 - p_hit + p_miss) if (1.0 - p_hit + p_miss) > 0 else 1.0


def modelled_errors(cell: dict[str, Any], n: int, seed: int = 0,
                    lengths_mm: np.ndarray | None = None,
                    angles_deg: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """``n`` (along, across) errors drawn from one cell of the model (no time correlation);
    with ``lengths_mm`` (one per draw), each from its visible length's bin (``by_length``), and
    with ``angles_deg`` shifted along by its angle bin's ``along_shift_by_angle``."""
    rng = np.random.default_rng(seed)
    by_length = cell.get("by_length") or []
    where = np.zeros(n, int) if lengths_mm is None else bins_of(LENGTH_BINS_MM, lengths_mm)
    e = np.empty((n, 2))
    for j, name in enumerate(("along", "across")):
        z = rng.standard_t(cell[name]["df"], size=n)
        for b in np.unique(where):
            fit = (by_length[b] if lengths_mm is not None and b < len(by_length) else None) \
                or cell  # fmt: skip
            sel, f = where == b, fit[name]
            e[sel, j] = f["bias"] + z[sel] * np.where(z[sel] > 0, f["scale_hi"], f["scale_lo"])
    if angles_deg is not None and cell.get("along_shift_by_angle"):
        e[:, 0] += np.asarray(cell["along_shift_by_angle"])[bins_of(ANGLE_BINS_DEG, angles_deg)]
    outliers = np.asarray(cell.get("outliers") or [], dtype=float)
    if len(outliers):
        swap = rng.uniform(size=n) < cell["outlier_rate"]
        e[swap] = outliers[rng.integers(len(outliers), size=int(swap.sum()))]
    return e


def _measured_errors(rows: Sequence[dict[str, Any]], kind: str) -> np.ndarray:
    e = [[r["along_mm"], r["across_mm"]] for r in rows if r["kind"] == kind and r["detected"]]
    return np.asarray(e, dtype=float).reshape(-1, 2)


def plot_fit(
    rows: Sequence[dict[str, Any]], model: dict[str, Any], path: str | os.PathLike
) -> dict[str, Any]:
    """Detection against visible length and the in-plane error distributions, measured vs
    modelled (pooled media); returns the figures compared."""
    pooled = model["media"]["pooled"]
    fig = Figure(figsize=(17, 3.8))
    ax_det, ax_along, ax_across, ax_target = fig.subplots(1, 4)
    length = np.array([r["length_mm"] for r in rows])
    det = np.array([r["detected"] for r in rows])
    kinds = np.array([r["kind"] for r in rows])
    edges = [*LENGTH_BINS_MM, max(40.0, float(length.max()) + 1.0)]
    centres = [(a + b) / 2 for a, b in zip(edges[:-1], edges[1:], strict=True)]
    for kind, colour in (("in_plane", "tab:blue"), ("crossing", "tab:orange")):
        cell = pooled[kind]
        measured = [det[(kinds == kind) & (length >= a) & (length < b)].mean()
                    if np.any((kinds == kind) & (length >= a) & (length < b)) else np.nan
                    for a, b in zip(edges[:-1], edges[1:], strict=True)]  # fmt: skip
        modelled = [stationary_detection(h, m) for h, m in
                    zip(cell["p_detect_after_hit"], cell["p_detect_after_miss"], strict=True)]
        ax_det.plot(centres, measured, "o", color=colour, label=f"{kind} measured")
        ax_det.plot(centres, modelled, "-", color=colour, label=f"{kind} model")
    ax_det.set_xlabel("visible shaft length (mm)")
    ax_det.set_ylabel("detection rate")
    ax_det.set_ylim(0, 1.05)
    ax_det.legend(fontsize=7)
    measured_e = _measured_errors(rows, "in_plane")
    # drawn at the measured frames' visible lengths: the model's errors depend on them
    found = [r for r in rows if r["kind"] == "in_plane" and r["detected"]]
    lengths = np.array([r["length_mm"] for r in found])
    angles = np.array([r["angle_deg"] for r in found])
    model_e = modelled_errors(pooled["in_plane"], len(lengths), lengths_mm=lengths,
                              angles_deg=angles) if len(lengths) else np.empty((0, 2))  # fmt: skip
    bins = np.linspace(-OUTLIER_MM, OUTLIER_MM, 61)
    for ax, j, name in ((ax_along, 0, "along the shaft"), (ax_across, 1, "across the shaft")):
        ax.hist(measured_e[:, j], bins=bins, density=True, alpha=0.5, label="measured")
        ax.hist(model_e[:, j], bins=bins, density=True, histtype="step", lw=1.5, label="model")
        ax.set_yscale("log")
        ax.set_xlabel(f"tip error {name} (mm)")
        ax.legend(fontsize=7)
    target = _plot_target(ax_target, rows, pooled["target"])
    fig.suptitle("Surrogate fit (all media pooled; in-plane detections, the target's)")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    atomic_savefig(fig, path, dpi=100)

    def p95(e: np.ndarray) -> float:
        return float(np.percentile(np.linalg.norm(e, axis=1), 95)) if len(e) else float("nan")

    in_plane = kinds == "in_plane"
    cell = pooled["in_plane"]
    per_bin = [stationary_detection(h, m) for h, m in
               zip(cell["p_detect_after_hit"], cell["p_detect_after_miss"], strict=True)]
    counts = [np.sum(in_plane & (length >= a) & (length < b))
              for a, b in zip(edges[:-1], edges[1:], strict=True)]  # fmt: skip
    long_run = float(np.average(per_bin, weights=counts)) if sum(counts) else float("nan")
    return {
        "in_plane_detection_rate": {"measured": float(det[in_plane].mean()),
                                    "modelled": float(long_run)},
        "in_plane_error_median_mm": {
            "measured": float(np.median(np.linalg.norm(measured_e, axis=1))),
            "modelled": float(np.median(np.linalg.norm(model_e, axis=1)))},
        "in_plane_error_p95_mm": {"measured": p95(measured_e), "modelled": p95(model_e)},
        **target,
    }  # fmt: skip


def _plot_target(ax: Any, rows: Sequence[dict[str, Any]],
                 target: dict[str, Any]) -> dict[str, Any]:  # fmt: skip
    """The target's along-shaft error against the tip-to-target gap: the measured median and
    10-90 % band per gap bin against the model's quantiles, on the frames the needle did not
    cover; returns the detection rate and the error's median there, measured and modelled (the
    model's gap cells weighted by the measured frames in each)."""
    rows = [r for r in rows if not r["target_covered"]]
    geo = [target_axes(r) for r in rows]
    e = np.array([g["target_along_mm"] for g in geo], dtype=float)
    gap = np.array([g["gap_mm"] for g in geo], dtype=float)
    detected = np.array([r["target_detected"] for r in rows], dtype=bool)
    found = detected & (np.abs(e) < OUTLIER_MM)
    where = bins_of(GAP_BINS_MM, gap)
    levels = np.asarray(QUANTILE_LEVELS)
    x = np.arange(len(GAP_BINS_MM))
    measured = np.array([np.percentile(e[found & (where == b)], (10, 50, 90))
                         if np.sum(found & (where == b)) else (np.nan,) * 3 for b in x])
    cells = [cell or target for cell in target["by_gap"]]
    modelled = np.array([np.interp((0.1, 0.5, 0.9), levels, c["along_q"]) for c in cells])
    ax.fill_between(x, measured[:, 0], measured[:, 2], alpha=0.3, label="measured 10-90 %")
    ax.plot(x, measured[:, 1], "o", label="measured median")
    ax.plot(x, modelled[:, 1], "-", color="k", label="model median")
    ax.plot(x, modelled[:, [0, 2]], "--", color="k", lw=0.8)
    ax.set_xticks(x, [f"{g:g}" for g in GAP_BINS_MM], fontsize=7)
    ax.set_xlabel("tip-to-target gap along the shaft, bin from (mm)")
    ax.set_ylabel("target error along the shaft (mm)")
    ax.legend(fontsize=7)
    frames = np.array([np.sum(where == b) for b in x])
    hits = np.array([np.sum(found & (where == b)) for b in x])
    p_detect = np.array([c["p_detect"] for c in cells])
    nan = float("nan")
    return {
        "target_detection_rate_uncovered": {
            "measured": float(detected.mean()) if rows else nan,
            "modelled": float(np.average(p_detect, weights=frames)) if frames.sum() else nan},
        "target_along_error_median_mm": {
            "measured": float(np.median(e[found])) if found.any() else nan,
            "modelled": float(np.average(modelled[:, 1], weights=hits)) if hits.sum() else nan},
    }  # fmt: skip
