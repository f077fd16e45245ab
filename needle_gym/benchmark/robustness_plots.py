"""The robustness sweep's figures: one panel per axis, one line per localizer (series).

The levels are plotted at equal spacing in the axis's order (mild to failure; some axes' values
fall, e.g. the needle's echo), labelled with their values. Built on
:class:`matplotlib.figure.Figure` (no pyplot state), written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym.io import atomic_savefig

PathLike = str | os.PathLike[str]
Table = Mapping[str, Mapping[str, Any]]  # axis -> {levels, unit, <series>: {figure: [per level]}}


def _grid(n: int) -> tuple[Figure, np.ndarray]:
    cols = min(4, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.3 * cols, 2.6 * rows + 0.6))
    return fig, fig.subplots(rows, cols, squeeze=False)


def _nan(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _panel(ax: Any, name: str, entry: Mapping[str, Any]) -> np.ndarray:
    x = np.arange(len(entry["levels"]))
    ax.set_xticks(x, [f"{v:g}" for v in entry["levels"]], fontsize=7)
    ax.set_title(name, fontsize=9)
    ax.set_xlabel(entry.get("unit", ""), fontsize=7)
    ax.tick_params(axis="y", labelsize=7)
    return x


def _series_band(figures: Mapping[str, Any], key: str, ci_key: str) -> tuple[Any, np.ndarray]:
    """One series' values per level and their 95 % band (NaN where a cell has none)."""
    ci = np.array([c if c else (np.nan, np.nan) for c in figures[ci_key]], float)
    return _nan(figures[key]), ci


def _plot_levels(table: Table, series: Sequence[str], path: PathLike, *, key: str, ci_key: str,
                 ylabel: str, title: str, reference: float, log: bool) -> None:  # fmt: skip
    """A panel per axis, a line per series with its band, a dashed reference line."""
    fig, axes = _grid(len(table))
    for ax, (name, entry) in zip(axes.flat, table.items(), strict=False):
        x = _panel(ax, name, entry)
        for k, s in enumerate(series):
            figures = entry.get(s)
            if not figures:
                continue
            value, ci = _series_band(figures, key, ci_key)
            if log:  # a zero error would leave the log axis
                value, ci = np.clip(value, 1e-2, None), ci.clip(1e-2)
            ax.plot(x, value, "o-", color=f"C{k}", ms=3, lw=1.2, label=s)
            ax.fill_between(x, ci[:, 0], ci[:, 1], color=f"C{k}", alpha=0.15, lw=0)
        ax.axhline(reference, color="k", lw=0.7, ls="--")
        if log:
            ax.set_yscale("log")
        else:
            ax.set_ylim(-0.03, 1.03)
    for ax in list(axes.flat)[len(table) :]:
        ax.set_visible(False)
    axes[0, 0].set_ylabel(ylabel, fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper right", ncol=max(1, len(labels)), fontsize=8)
    fig.suptitle(title, fontsize=10, x=0.01, y=0.995, ha="left")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.95))
    atomic_savefig(fig, path, dpi=90)


def plot_success_vs_level(table: Table, series: Sequence[str], path: PathLike) -> None:
    """Success rate against level, with Wilson 95 % bands and the 0.8 breaking line."""
    _plot_levels(table, series, path, key="success_rate", ci_key="success_ci95",
                 ylabel="success (Wilson 95 %)", reference=0.8, log=False,
                 title="Success against perturbation level (dashed: 0.8, the breaking point)")


def plot_error_vs_level(table: Table, series: Sequence[str], path: PathLike) -> None:
    """Median final tip-to-target error against level (log scale), with bootstrap bands."""
    _plot_levels(table, series, path, key="final_error_mm_median", ci_key="final_error_mm_ci95",
                 ylabel="final error mm (median, 95 %)", reference=1.0, log=True,
                 title="Final error against perturbation level (dashed: the 1 mm tolerance)")
