"""The benchmark report's figures: success with intervals, final errors, Fig. 4, profiles.

Built on :class:`matplotlib.figure.Figure` (no pyplot state), written atomically.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym.benchmark.jobs import EpisodeRecord, EpisodeTrace
from needle_gym.benchmark.summary import normalised_score, performance_profile
from needle_gym.io import atomic_savefig

PathLike = str | os.PathLike[str]
Table = Mapping[str, Mapping[str, Mapping[str, Any]]]  # scenario -> agent -> figures


def _agents(table: Table) -> list[str]:
    return list(dict.fromkeys(a for per_agent in table.values() for a in per_agent))


def plot_success(table: Table, path: PathLike) -> None:
    """Success rate per scenario and agent, with Wilson 95 % interval bars."""
    scenarios, agents = list(table), _agents(table)
    width = 0.8 / max(1, len(agents))
    fig = Figure(figsize=(max(7.0, 0.9 * len(scenarios) + 2), 4.2))
    ax = fig.subplots()
    x = np.arange(len(scenarios))
    for k, agent in enumerate(agents):
        rows = [table[s].get(agent, {}) for s in scenarios]
        rate = np.array([r.get("success_rate") or 0.0 for r in rows])
        ci = np.array([r.get("success_ci95") or (0.0, 0.0) for r in rows], dtype=float)
        err = np.vstack([rate - ci[:, 0], ci[:, 1] - rate]).clip(min=0)
        ax.bar(x + (k - (len(agents) - 1) / 2) * width, rate, width, yerr=err, capsize=3,
               label=agent)  # fmt: skip
    ax.axhspan(0.2, 0.85, color="tab:green", alpha=0.08, label="headroom band 0.2-0.85")
    ax.set_xticks(x, scenarios, rotation=30, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (Wilson 95 %)")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("Success per scenario")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)


def plot_final_errors(records: Mapping[str, Sequence[EpisodeRecord]], path: PathLike) -> None:
    """Final tip-to-target error distributions per scenario and agent (box plots, log scale)."""
    scenarios = list(records)
    agents = list(dict.fromkeys(r.agent for recs in records.values() for r in recs))
    fig = Figure(figsize=(max(7.0, 0.9 * len(scenarios) + 2), 4.2))
    ax = fig.subplots()
    width = 0.8 / max(1, len(agents))
    for k, agent in enumerate(agents):
        data = [[max(r.final_error_mm, 1e-3) for r in records[s]
                 if r.agent == agent and not r.error and np.isfinite(r.final_error_mm)] or [np.nan]
                for s in scenarios]  # fmt: skip
        pos = np.arange(len(scenarios)) + (k - (len(agents) - 1) / 2) * width
        box = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                         flierprops={"markersize": 2}, manage_ticks=False)
        for patch in box["boxes"]:
            patch.set_facecolor(f"C{k}")
            patch.set_alpha(0.6)
        ax.plot([], [], "s", color=f"C{k}", label=agent)
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="tolerance 1 mm")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(scenarios)), scenarios, rotation=30, ha="right")
    ax.set_ylabel("final error (mm)")
    ax.legend(fontsize=8)
    ax.set_title("Final tip-to-target error")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)


def plot_tip_error(traces: Mapping[str, EpisodeTrace], path: PathLike) -> None:
    """Kalman tip error and tip-to-target distance against time, one episode per scenario
    (the paper's Fig. 4)."""
    n = len(traces)
    fig = Figure(figsize=(9, 1.6 * n + 0.6))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for ax, (name, tr) in zip(axes[:, 0], traces.items(), strict=True):
        t = np.asarray(tr.time_s)
        ax.plot(t, tr.tip_estimate_error_mm, color="tab:blue", label="Kalman tip error")
        ax.plot(t, tr.target_distance_mm, color="tab:orange", alpha=0.7, label="tip to target")
        ax.set_yscale("log")
        ax.set_ylabel(name, fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Tip error against time, first episode per scenario (mm; cf. Fig. 4)")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.98))  # room for the title
    atomic_savefig(fig, path, dpi=100)


def plot_performance_profile(records: Sequence[EpisodeRecord], path: PathLike) -> None:
    """Fraction of episodes with a normalised score above tau, per agent, pooled over
    scenarios (Agarwal et al. 2021)."""
    taus = np.linspace(0.0, 1.0, 101)
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    for agent in dict.fromkeys(r.agent for r in records):
        scores = [normalised_score(r) for r in records if r.agent == agent and not r.error]
        ax.plot(taus, performance_profile(scores, taus), label=agent)
    ax.set_xlabel("normalised score tau")
    ax.set_ylabel("fraction of episodes with score > tau")
    ax.set_ylim(0, 1.02)
    ax.legend()
    ax.set_title("Performance profile (all scenarios)")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=100)
