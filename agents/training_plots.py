"""The training curve: evaluation return and success rate against training steps.

Built on :class:`matplotlib.figure.Figure` (no pyplot state), written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from needle_gym.io import atomic_savefig


def _column(rows: Sequence[Mapping[str, Any]], key: str) -> list[float]:
    values = [row.get(key) for row in rows]
    return [math.nan if v is None else float(v) for v in values]


def plot_training_curve(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str],
                        title: str = "training") -> Path:  # fmt: skip
    """Plot the evaluations of a run (rows of ``evaluations.csv``) to a PNG.

    Top: the evaluation return (mean, +- one std across episodes) and, when recorded, the mean
    return of the recent training episodes. Bottom: the evaluation success rate with its Wilson
    95 % interval.
    """
    if not rows:
        raise ValueError(f"no evaluations to plot in {path}")
    steps = _column(rows, "timesteps")
    mean, std = _column(rows, "return_mean"), _column(rows, "return_std")
    fig = Figure(figsize=(7, 5.5))
    ax_ret, ax_succ = fig.subplots(2, 1, sharex=True)
    ax_ret.plot(steps, mean, "o-", color="C0", label="evaluation (mean +- std)")
    below = [m - s for m, s in zip(mean, std, strict=True)]
    above = [m + s for m, s in zip(mean, std, strict=True)]
    ax_ret.fill_between(steps, below, above, color="C0", alpha=0.2)
    train = _column(rows, "train_return_mean")
    if any(not math.isnan(v) for v in train):
        ax_ret.plot(steps, train, "s--", color="C1", label="training episodes (recent mean)")
    ax_ret.set_ylabel("episode return")
    ax_ret.set_title(title)
    ax_ret.legend(loc="best", fontsize="small")
    ax_ret.grid(alpha=0.3)
    rate = _column(rows, "success_rate")
    low, high = _column(rows, "success_ci95_low"), _column(rows, "success_ci95_high")
    ax_succ.plot(steps, rate, "o-", color="C2", label="success rate")
    ax_succ.fill_between(steps, low, high, color="C2", alpha=0.2, label="Wilson 95 %")
    ax_succ.set_ylim(-0.05, 1.05)
    ax_succ.set_xlabel("training steps")
    ax_succ.set_ylabel("success rate")
    ax_succ.legend(loc="best", fontsize="small")
    ax_succ.grid(alpha=0.3)
    fig.tight_layout()
    return atomic_savefig(fig, path, dpi=100)
