"""The surrogate fit's figure: measured against modelled, for a person to judge the fit."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym.evaluation.surrogate_fit import LENGTH_BINS_MM, OUTLIER_MM
from needle_gym.io import atomic_savefig


def stationary_detection(p_hit: float, p_miss: float) -> float:
    """The long-run detection rate of the two-state chain (after a hit, after a miss)."""
    return p_miss / (1.0 - p_hit + p_miss) if (1.0 - p_hit + p_miss) > 0 else 1.0


def modelled_errors(cell: dict[str, Any], n: int, seed: int = 0,
                    lengths_mm: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """``n`` (along, across) errors drawn from one cell of the model (no time correlation);
    with ``lengths_mm`` (one per draw), each from its visible length's bin (``by_length``)."""
    rng = np.random.default_rng(seed)
    by_length = cell.get("by_length") or []
    where = np.zeros(n, int) if lengths_mm is None else \
        np.clip(np.searchsorted(LENGTH_BINS_MM, lengths_mm, side="right") - 1, 0,
                len(LENGTH_BINS_MM) - 1)  # fmt: skip
    e = np.empty((n, 2))
    for j, name in enumerate(("along", "across")):
        z = rng.standard_t(cell[name]["df"], size=n)
        for b in np.unique(where):
            fit = (by_length[b] if lengths_mm is not None and b < len(by_length) else None) \
                or cell  # fmt: skip
            sel, f = where == b, fit[name]
            e[sel, j] = f["bias"] + z[sel] * np.where(z[sel] > 0, f["scale_hi"], f["scale_lo"])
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
    fig = Figure(figsize=(13, 3.8))
    ax_det, ax_along, ax_across = fig.subplots(1, 3)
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
    lengths = np.array([r["length_mm"] for r in rows if r["kind"] == "in_plane" and r["detected"]])
    model_e = modelled_errors(pooled["in_plane"], len(lengths), lengths_mm=lengths) \
        if len(lengths) else np.empty((0, 2))  # fmt: skip
    bins = np.linspace(-OUTLIER_MM, OUTLIER_MM, 61)
    for ax, j, name in ((ax_along, 0, "along the shaft"), (ax_across, 1, "across the shaft")):
        ax.hist(measured_e[:, j], bins=bins, density=True, alpha=0.5, label="measured")
        ax.hist(model_e[:, j], bins=bins, density=True, histtype="step", lw=1.5, label="model")
        ax.set_yscale("log")
        ax.set_xlabel(f"tip error {name} (mm)")
        ax.legend(fontsize=7)
    fig.suptitle("Surrogate fit (all media pooled; in-plane detections)")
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
    }  # fmt: skip
