"""The figures of the evaluation programs, each written atomically to a file.

Built on :class:`matplotlib.figure.Figure`, not pyplot: no backend is chosen and no global
figure state is left behind, so they are safe to call from a library or a notebook.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym.benchmark.episodes import EpisodeLog
from needle_gym.config import SimConfig
from needle_gym.io import atomic_savefig, atomic_write

PathLike = str | os.PathLike[str]


def plot_tip_error(logs_by_medium: Mapping[str, Sequence[EpisodeLog]], path: PathLike) -> None:
    """Localizer and Kalman tip error against time, first episode per medium (cf. Fig. 4)."""
    n = len(logs_by_medium)
    fig = Figure(figsize=(9, 2.2 * n))
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)
    for ax, (medium, logs) in zip(axes[:, 0], logs_by_medium.items(), strict=True):
        lg = logs[0]
        t = np.asarray(lg.time_s)
        ax.plot(t, lg.localizer_error_mm, "+", ms=4, color="tab:grey", label="localizer '*'")
        ax.plot(t, lg.tip_estimate_error_mm, "-", color="tab:blue", label="Kalman 'o'")
        mis = np.asarray(lg.misaligned, dtype=bool)
        if mis.any():
            ax.fill_between(t, 0, 1, where=mis, transform=ax.get_xaxis_transform(),
                            color="tab:red", alpha=0.15, label="misaligned")  # fmt: skip
        ax.set_ylabel(f"{medium}\nerror (mm)")
        ax.set_ylim(bottom=0)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Tip estimation error against time (first episode per medium; cf. Fig. 4)")
    atomic_savefig(fig, path, dpi=100)


def plot_force(logs_by_medium: Mapping[str, Sequence[EpisodeLog]], path: PathLike) -> None:
    """Applied force against insertion depth, first episode per medium."""
    fig = Figure(figsize=(8, 5))
    ax = fig.subplots()
    for medium, logs in logs_by_medium.items():
        ax.plot(logs[0].depth_mm, logs[0].force_n, label=medium)
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("applied force (N)")
    ax.legend()
    ax.set_title("Needle force against depth (first episode per medium)")
    atomic_savefig(fig, path, dpi=100)


def plot_success(table: Mapping[str, Mapping[str, Any]], path: PathLike, agent: str = "PD") -> None:
    """Success rate per medium, as a bar chart (``table``: a summary per medium)."""
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    media = list(table)
    ax.bar(media, [table[m]["success_rate"] for m in media], color="tab:green")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.set_title(f"{agent} success by medium")
    atomic_savefig(fig, path, dpi=100)


def write_gif(frames: Sequence[np.ndarray], path: PathLike, fps: float) -> None:
    """An animated GIF of every other frame at half size, playing at ``fps / 2`` frames/s."""
    import cv2
    import imageio.v3 as iio

    small = [cv2.resize(f, (f.shape[1] // 2, f.shape[0] // 2)) for f in frames[::2]]
    data = iio.imwrite("<bytes>", np.stack(small), extension=".gif", duration=2000 / fps, loop=0)
    atomic_write(path, data)


def plot_tracking_grid(result: Mapping[str, Any], path: PathLike) -> None:
    """Kalman RMS over a tracking study's Q/R grid (``result``: what ``study`` returns)."""
    grid = np.array(result["grid_rmse_mm"])
    fig = Figure(figsize=(7, 5))
    ax = fig.subplots()
    im = ax.imshow(grid, cmap="viridis_r", origin="lower")
    ax.set_xticks(range(len(result["grid_std_mm"])), [f"{v:g}" for v in result["grid_std_mm"]])
    ax.set_yticks(range(len(result["grid_accel_mm_s2"])),
                  [f"{v:g}" for v in result["grid_accel_mm_s2"]])  # fmt: skip
    ax.set_xlabel("measurement noise std, R (mm)")
    ax.set_ylabel("process noise: acceleration std, Q (mm/s²)")
    for (i, j), v in np.ndenumerate(grid):
        ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w", fontsize=8)
    fig.colorbar(im, ax=ax, label="Kalman RMS error (mm)")
    ax.set_title(f"Kalman RMS over {result['runs']} runs, {result['frames']} frames")
    atomic_savefig(fig, path, dpi=100)


def plot_mesh_snapshots(
    cfg: SimConfig, snapshots: Sequence[Mapping[str, Any]], triangles: np.ndarray, path: PathLike
) -> None:
    """The deformed mesh at each snapshot of an insertion (cf. Fig. 5)."""
    entry = np.asarray(cfg.geometry.entry_mm)
    fig = Figure(figsize=(13, 7))
    axes = fig.subplots(2, (len(snapshots) + 1) // 2, sharex=True, sharey=True)
    umax = max(float(s["u"].max()) for s in snapshots) or 1.0
    for ax, snap in zip(axes.ravel(), snapshots, strict=False):
        x, y = snap["nodes"][:, 0], snap["nodes"][:, 1]
        tc = ax.tripcolor(x, y, triangles, snap["u"], shading="gouraud", vmin=0, vmax=umax)
        ax.triplot(x, y, triangles, color="k", lw=0.3)
        ax.plot(x, y, "o", ms=2, mfc="none", mec="k", mew=0.4)
        ax.plot([entry[0], snap["tip"][0]], [entry[1], snap["tip"][1]], "r-", lw=1.5)
        ax.plot(*snap["tip"], "r+", ms=10, mew=2)
        ax.plot(*snap["target"], "bx", ms=8)
        ax.set_title(f"t = {snap['time_s']:.2f} s")
        ax.set_aspect("equal")
    axes.ravel()[0].invert_yaxis()  # image convention: depth grows downward
    fig.colorbar(tc, ax=axes, label="|displacement| (mm)", shrink=0.8)
    fig.suptitle(
        f"{cfg.medium}: E = {cfg.tissue.youngs_modulus_kpa:g} kPa, nu = "
        f"{cfg.tissue.poisson_ratio:g}, {cfg.tissue.nodes_along}x{cfg.tissue.nodes_across} nodes "
        "(red: needle, +: tip, x: target)"
    )
    atomic_savefig(fig, path, dpi=110)


def plot_insertion_forces(rows: Sequence[Mapping[str, Any]], path: PathLike) -> None:
    """Force components against depth, insertion solid and retraction dashed."""
    fig = Figure(figsize=(8, 5))
    ax = fig.subplots()
    for phase, style in (("insert", "-"), ("retract", "--")):
        part = [r for r in rows if r["phase"] == phase]
        depth = [r["depth_mm"] for r in part]
        for key, color in (
            ("f_applied_n", "k"),
            ("f_stiffness_n", "tab:blue"),
            ("f_friction_n", "tab:orange"),
            ("f_cutting_n", "tab:green"),
        ):
            label = f"{key[2:-2]} ({phase})"
            ax.plot(depth, [r[key] for r in part], style, color=color, label=label)
    ax.axhline(0, color="grey", lw=0.5)
    ax.set_xlabel("insertion depth (mm)")
    ax.set_ylabel("force along the axis (N)")
    ax.legend(ncol=2, fontsize=8)
    ax.set_title("Needle forces against depth (insertion solid, retraction dashed)")
    atomic_savefig(fig, path, dpi=110)


def plot_rms_surface(
    surface: Mapping[str, Sequence[Any]], best: tuple[float, float], path: PathLike,
    labels: tuple[str, str] = ("process noise: acceleration std, Q (mm/s²)",
                               "measurement noise std, R (mm)"),
) -> None:  # fmt: skip
    """Kalman RMS around the tuned optimum (``surface``: what ``tracking_tuning.surface`` gives)."""
    q, r, value = np.array(surface["q"]), np.array(surface["r"]), np.array(surface["value"])
    fig = Figure(figsize=(7, 5))
    ax = fig.subplots()
    low = float(np.nanmin(value))
    mesh = ax.pcolormesh(r, q, value, cmap="viridis_r", shading="nearest", vmin=low,
                         vmax=3 * low)  # fmt: skip
    levels = low * np.array([1.02, 1.05, 1.1, 1.25, 1.5, 2.0])
    cs = ax.contour(r, q, value, levels=levels, colors="w", linewidths=0.8)
    ax.clabel(cs, fmt="%.2f", fontsize=7)
    ax.plot(best[1], best[0], "r*", ms=12, label=f"optimum: Q {best[0]:.3g}, R {best[1]:.3g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(labels[1])
    ax.set_ylabel(labels[0])
    ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(mesh, ax=ax, label="Kalman RMS error (mm), clipped at 3x the least")
    ax.set_title("Kalman RMS around the optimum (all runs)\ncontours at 1.02, 1.05, 1.1, 1.25, "
                 "1.5 and 2 x the least", fontsize=10)  # fmt: skip
    atomic_savefig(fig, path, dpi=100)


def plot_tip_error_runs(series: Sequence[Mapping[str, Any]], path: PathLike) -> None:
    """Raw measurement and Kalman tip error against time, one row per run (the paper's Fig. 4)."""
    fig = Figure(figsize=(9, 2.2 * len(series)))
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, s in zip(axes, series, strict=True):
        t = np.asarray(s["time_s"])
        raw = np.where(s["detected"], s["raw_error_mm"], np.nan)
        ax.plot(t, raw, "+", ms=4, color="tab:grey", label="measurement '*'")
        ax.plot(t, s["kalman_error_mm"], "-", color="tab:blue", label="Kalman 'o'")
        mis = np.asarray(s["misaligned"], dtype=bool)
        if mis.any():
            ax.fill_between(t, 0, 1, where=mis, transform=ax.get_xaxis_transform(),
                            color="tab:red", alpha=0.15, label="misaligned")  # fmt: skip
        ax.axvline(t[len(t) // 2 - 1], color="k", lw=0.6, ls="--")
        ax.set_ylabel("error (mm)")
        ax.set_ylim(bottom=0)
        ax.set_title(s["label"], fontsize=9, loc="left")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("time (s): insertion, then retraction (dashed line)")
    atomic_savefig(fig, path, dpi=100)
