"""Fit ``sensing="surrogate"``'s model from recorded image-loop frames.

    frames = record_frames(["default", "misaligned", "steep", "moving_target"], episodes=40)
    model = fit_model(frames)            # the YAML that configs/surrogate/default.yaml holds

Frames are recorded in the image loop (renderer -> localizer -> target detector) under a PD
controller with exploration noise (speeds, stops and reversals the policies will visit), with
training-range seeds. Each row is one frame: what the frame showed of the shaft (from the
renderer's geometry), what the localizer reported, and the target detector's outcome. The model
it fits is described in :mod:`needle_gym.envs.surrogate`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from scipy import stats
from tqdm import tqdm

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.config import MEDIA
from needle_gym.envs.surrogate import CLASSES, MODEL_VERSION, STILL_MM
from needle_gym.geometry import axis_direction

LENGTH_BINS_MM = (0.0, 2.0, 4.0, 6.0, 9.0, 13.0, 20.0)
OUTLIER_MM = 3.0  # a detection this far from the visible point is an outlier (a false line)
MAX_OUTLIERS = 200
MIN_CELL = 8  # fewer frames in a cell: the pooled media's value
RECORD_SEED = 500_000  # training-range seeds (evaluation seeds start at 1e9)
MIN_ERRORS = 60  # fewer detections in a length bin: its errors are the kind's overall fit
MAX_DEVIATIONS = 400  # still frames' recorded deviations kept in the model, evenly spread


def _kind(visible: dict[str, Any]) -> str:
    if visible["tip_mm"] is None:
        return "hidden"
    return "in_plane" if visible["reaches_tip"] else "crossing"


def frame_row(info: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """One frame's features and outcomes (errors in the shaft's frame, image mm)."""
    offset = np.asarray(info["probe_offset_mm"], dtype=float)
    vis, loc = info["visible"], info["localizer"]
    u = axis_direction(params["insertion_angle_deg"])
    n = np.array([-u[1], u[0]])
    kind = _kind(vis)
    along = across = angle_err = np.nan
    if loc["detected"]:
        anchor = info["true_tip_mm"] if kind == "hidden" else vis["tip_mm"]
        e = np.asarray(loc["tip_mm"], dtype=float) - (np.asarray(anchor, dtype=float) - offset)
        along, across = float(e @ u), float(e @ n)
        angle_err = float(loc["angle_deg"] - params["insertion_angle_deg"])
    target = info["target_detector"]
    dx = dy = np.nan
    if target["detected"]:
        true_mm = np.asarray(info["true_target_mm"], dtype=float) - offset
        d = np.asarray(target["centre_mm"], dtype=float) - true_mm
        dx, dy = float(d[0]), float(d[1])
    tip, tgt = np.asarray(info["true_tip_mm"], float), np.asarray(info["true_target_mm"], float)
    return {"medium": params["medium"], "kind": kind, "length_mm": float(vis["length_mm"]),
            "tip_x_mm": float(tip[0]), "tip_y_mm": float(tip[1]),
            "target_x_mm": float(tgt[0]), "target_y_mm": float(tgt[1]),
            "detected": bool(loc["detected"]), "along_mm": along, "across_mm": across,
            "angle_error_deg": angle_err, "target_detected": bool(target["detected"]),
            "target_dx_mm": dx, "target_dy_mm": dy}  # fmt: skip


def record_frames(
    scenarios: Sequence[str], episodes: int, seed: int = 0, progress: bool = True,
    exploration: float = 0.15,
) -> list[dict[str, Any]]:
    """Image-loop frames of a PD controller with Gaussian action noise, in each scenario."""
    from agents.pd import PDAgent

    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(scenarios) * episodes, desc="recording", file=sys.stderr,
               disable=not progress, mininterval=2.0)  # fmt: skip
    for k, name in enumerate(scenarios):
        env = gym.make("NeedleInsert-v0", scenario=name)
        mode = env.unwrapped.base_config.env.control_mode
        agent = PDAgent.from_config(mode)
        for i in range(episodes):
            episode_seed = RECORD_SEED + 10_000 * seed + 1_000 * k + i
            rng = np.random.default_rng(episode_seed)
            obs, info = env.reset(seed=episode_seed)
            params, done, frame = info["params"], False, 0
            ep_id = k * episodes + i
            rows.append({"episode": ep_id, "frame": frame, **frame_row(info, params)})
            while not done:
                action = agent.predict(obs)[0] + exploration * rng.standard_normal(1)
                obs, _, term, trunc, info = env.step(np.clip(action, -1, 1).astype(np.float32))
                done, frame = term or trunc, frame + 1
                rows.append({"episode": ep_id, "frame": frame, **frame_row(info, params)})
            bar.update()
        env.close()
    bar.close()
    add_motion(rows)
    return rows


def add_motion(rows: list[dict[str, Any]]) -> None:
    """Each row's ``motion_mm``: how far the true tip or target moved since the episode's last
    frame (NaN on its first): below :data:`STILL_MM` the frame may be the last one again."""
    for i, r in enumerate(rows):
        prev = rows[i - 1] if i else None
        if prev is None or prev["episode"] != r["episode"]:
            r["motion_mm"] = float("nan")
            continue
        tip = np.hypot(r["tip_x_mm"] - prev["tip_x_mm"], r["tip_y_mm"] - prev["tip_y_mm"])
        tgt = np.hypot(r["target_x_mm"] - prev["target_x_mm"],
                       r["target_y_mm"] - prev["target_y_mm"])  # fmt: skip
        r["motion_mm"] = float(max(tip, tgt))


def read_frames(path: str) -> list[dict[str, Any]]:
    """Frames written by ``needle-gym fit-surrogate`` (frames.csv), to fit again."""
    import csv

    def value(key: str, text: str) -> Any:
        if key in ("episode", "frame"):
            return int(text)
        if key in ("detected", "target_detected"):
            return text == "True"
        if key in ("medium", "kind"):
            return text
        return float(text) if text else float("nan")

    with open(path, newline="") as f:
        return [{k: value(k, v) for k, v in row.items()} for row in csv.DictReader(f)]


# ----------------------------------------------------------------------------- fitting


def _bin_of(length_mm: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted(LENGTH_BINS_MM, length_mm, side="right") - 1, 0,
                   len(LENGTH_BINS_MM) - 1)  # fmt: skip


def _previous_detected(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    prev = np.zeros(len(rows), bool)
    for i in range(1, len(rows)):
        same = rows[i]["episode"] == rows[i - 1]["episode"]
        prev[i] = same and rows[i - 1]["detected"]
    return prev


def _rate(hits: np.ndarray, fallback: float) -> float:
    if hits.size < MIN_CELL:
        return fallback
    return float((hits.sum() + 1.0) / (hits.size + 2.0))  # Laplace: never exactly 0 or 1


def _detection(rows, prev, kind: str, pooled: dict[str, Any] | None) -> dict[str, Any]:
    det = np.array([r["detected"] for r in rows])
    length = _bin_of(np.array([r["length_mm"] for r in rows]))
    out = {}
    for key, was in (("p_detect_after_hit", True), ("p_detect_after_miss", False)):
        sel = prev == was
        base = None if pooled is None else pooled[key]
        overall = _rate(det[sel], 0.5 if was else 0.05)  # a sparse cell's fallback
        if kind == "hidden":
            out[key] = overall if base is None else _rate(det[sel], base)
            continue
        # a sparse cell: this length's rate whatever came before, else the pooled media's
        marginal = [_rate(det[length == b], overall) for b in range(len(LENGTH_BINS_MM))]
        out[key] = [_rate(det[sel & (length == b)], marginal[b] if base is None else base[b])
                    for b in range(len(LENGTH_BINS_MM))]  # fmt: skip
    return out


def _errors(rows) -> dict[str, Any]:
    e = np.array([[r["along_mm"], r["across_mm"]] for r in rows if r["detected"]], dtype=float)
    if len(e) < MIN_CELL:
        return {}
    far = np.linalg.norm(e, axis=1) > OUTLIER_MM
    inl = e[~far]
    if len(inl) < MIN_CELL:
        inl = e
    fits = {name: _axis_fit(inl[:, j]) for j, name in enumerate(("along", "across"))}
    out = {**fits, "outlier_rate": float(far.mean()),
           "outliers": e[far][:MAX_OUTLIERS].round(3).tolist()}  # fmt: skip
    out["rho"] = _lag1(rows, fits)
    out["by_length"] = _errors_by_length(rows)
    return out


def _errors_by_length(rows) -> list[dict[str, Any] | None]:
    """Per visible-length bin, the inlier errors' split Student-t fits (along, across), or None
    for a sparse bin: a short shaft's tip is found further past its end (about 0.26 mm at the
    84th percentile with 4-6 mm showing, 0.03 mm beyond 13 mm)."""
    det = [r for r in rows if r["detected"]]
    e = np.array([[r["along_mm"], r["across_mm"]] for r in det], dtype=float).reshape(-1, 2)
    where = _bin_of(np.array([r["length_mm"] for r in det], dtype=float))
    inlier = np.linalg.norm(e, axis=1) <= OUTLIER_MM
    out: list[dict[str, Any] | None] = []
    for b in range(len(LENGTH_BINS_MM)):
        x = e[inlier & (where == b)]
        out.append(None if len(x) < MIN_ERRORS else
                   {name: _axis_fit(x[:, j]) for j, name in enumerate(("along", "across"))})
    return out


def _axis_fit(x: np.ndarray) -> dict[str, float]:
    """A split Student-t: the median, the tails' degrees of freedom, and a scale for each side
    (the along-shaft error is skewed: the tip is found past the end more than short of it)."""
    bias = float(np.median(x))  # the split point: each side holds half the mass
    df = float(np.clip(stats.t.fit(x, floc=bias)[0], 1.5, 100.0))
    for _ in range(3):  # scales from the quantiles, then the tails on the standardized values
        q = float(stats.t.ppf(0.8413, df))  # one sigma's quantile of the unit t
        lo = max((bias - float(np.percentile(x, 15.87))) / q, 1e-3)
        hi = max((float(np.percentile(x, 84.13)) - bias) / q, 1e-3)
        z = np.where(x > bias, (x - bias) / hi, (x - bias) / lo)
        df = float(np.clip(stats.t.fit(z, floc=0.0, fscale=1.0)[0], 1.5, 100.0))
    return {"bias": bias, "scale_lo": lo, "scale_hi": hi, "df": df}


def _lag1(rows, fits) -> float:
    """The lag-1 correlation of consecutive detected inlier errors (scale units), both axes,
    over the frames that moved (still frames: :func:`_still`)."""
    pairs = []
    for a, b in zip(rows[:-1], rows[1:], strict=True):
        if a["episode"] != b["episode"] or not (a["detected"] and b["detected"]):
            continue
        if b.get("motion_mm", math.inf) < STILL_MM:
            continue
        za = [_z(a[f"{k}_mm"], fits[k]) for k in ("along", "across")]
        zb = [_z(b[f"{k}_mm"], fits[k]) for k in ("along", "across")]
        if max(map(abs, za + zb)) < 6.0:
            pairs += list(zip(za, zb, strict=True))
    return _correlation(pairs, 0.0)


def _still(rows, detected: str, error: tuple[str, str],
           pooled: dict[str, Any] | None) -> dict[str, Any] | None:
    """Still frames (moved less than :data:`STILL_MM`): their detection chain, and their
    errors' deviations from the *anchor* (the error of the last frame that moved, or the run's
    first detection after misses). None (or the pooled media's) when there are too few."""
    chain, deviations = [], []
    prev, anchor = None, None
    for r in rows:
        if prev is None or r["episode"] != prev["episode"] or r["frame"] != prev["frame"] + 1:
            prev, anchor = r, None  # a new run (an episode's first frame, or a gap in a kind)
            if r[detected]:
                anchor = (r[error[0]], r[error[1]])
            continue
        if r.get("motion_mm", math.inf) >= STILL_MM:
            anchor = (r[error[0]], r[error[1]]) if r[detected] else None
        else:
            chain.append((prev[detected], r[detected]))
            if r[detected] and anchor is None:
                anchor = (r[error[0]], r[error[1]])
            elif r[detected]:
                deviations.append((r[error[0]] - anchor[0], r[error[1]] - anchor[1]))
        prev = r
    if len(chain) < MIN_CELL:
        return pooled
    after = np.array(chain, dtype=bool).reshape(-1, 2)
    base = pooled or {"p_detect_after_hit": 0.99, "p_detect_after_miss": 0.01}
    keep = np.unique(np.linspace(0, len(deviations) - 1, MAX_DEVIATIONS).astype(int)) \
        if deviations else []  # fmt: skip
    return {"p_detect_after_hit": _rate(after[after[:, 0], 1], base["p_detect_after_hit"]),
            "p_detect_after_miss": _rate(after[~after[:, 0], 1], base["p_detect_after_miss"]),
            "deviations": np.asarray(deviations)[keep].round(4).tolist() if deviations
            else (pooled or {}).get("deviations", []),
            "frames": len(chain)}  # fmt: skip


def _correlation(pairs: Sequence[tuple[float, float]], fallback: float) -> float:
    """The correlation of (this frame, next frame) standardized errors, clipped to [0, 0.999];
    ``fallback`` when there are too few pairs."""
    if len(pairs) < MIN_CELL:
        return fallback
    x, y = np.array(pairs, dtype=float).T
    return float(np.clip(np.corrcoef(x, y)[0, 1], 0.0, 0.999))


def _z(x: float, fit: dict[str, float]) -> float:
    d = x - fit["bias"]
    return d / (fit["scale_hi"] if d > 0 else fit["scale_lo"])


def _angle(rows) -> dict[str, float]:
    a = np.array([r["angle_error_deg"] for r in rows
                  if r["detected"] and r["kind"] == "in_plane"], dtype=float)  # fmt: skip
    a = a[np.abs(a) < 10.0]
    return {"bias": float(np.median(a)), "std": float(a.std())} if a.size else \
        {"bias": 0.0, "std": 1.0}  # fmt: skip


def _target(rows, pooled: dict[str, Any] | None) -> dict[str, Any]:
    det = np.array([r["target_detected"] for r in rows])
    d = np.array([[r["target_dx_mm"], r["target_dy_mm"]] for r in rows if r["target_detected"]])
    d = d[np.linalg.norm(d, axis=1) < OUTLIER_MM] if len(d) else d
    still = _still(rows, "target_detected", ("target_dx_mm", "target_dy_mm"),
                   None if pooled is None else pooled.get("still"))  # fmt: skip
    if len(d) < MIN_CELL:
        return {"p_detect": float(det.mean()), "bias_mm": [0.0, 0.0], "std_mm": [0.3, 0.3],
                "rho": 0.0, "still": still}  # fmt: skip
    bias, std = np.median(d, axis=0), np.maximum(d.std(axis=0), 1e-4)
    pairs = [((np.array([a["target_dx_mm"], a["target_dy_mm"]]) - bias) / std,
              (np.array([b["target_dx_mm"], b["target_dy_mm"]]) - bias) / std)
             for a, b in zip(rows[:-1], rows[1:], strict=True)
             if a["episode"] == b["episode"] and a["target_detected"] and b["target_detected"]
             and b.get("motion_mm", math.inf) >= STILL_MM]  # fmt: skip
    flat = [(xi, yi) for x, y in pairs if max(np.abs(x).max(), np.abs(y).max()) < 6.0
            for xi, yi in zip(x, y, strict=True)]  # fmt: skip
    return {"p_detect": float(det.mean()), "bias_mm": bias.round(4).tolist(),
            "std_mm": std.round(4).tolist(), "rho": _correlation(flat, 0.0),
            "still": still}  # fmt: skip


def _medium_model(rows, pooled: dict[str, Any] | None) -> dict[str, Any]:
    model: dict[str, Any] = {}
    previous = _previous_detected(rows)
    for kind in CLASSES:
        sel = [r for r in rows if r["kind"] == kind]
        prev = previous[[r["kind"] == kind for r in rows]]
        base = None if pooled is None else pooled[kind]
        cell = _detection(sel, prev, kind, base)
        errors = _errors(sel)
        if not errors:
            unit = {"bias": 0.0, "scale_lo": 0.3, "scale_hi": 0.3, "df": 5.0}
            errors = {k: base[k] for k in ("along", "across", "rho", "outlier_rate",
                                           "outliers", "by_length")} if base else \
                {"along": unit, "across": unit, "rho": 0.5, "outlier_rate": 0.0,
                 "outliers": [], "by_length": [None] * len(LENGTH_BINS_MM)}  # fmt: skip
        still = _still(sel, "detected", ("along_mm", "across_mm"),
                       None if base is None else base.get("still"))  # fmt: skip
        model[kind] = {**cell, **errors, "still": still, "frames": len(sel)}
    model["angle"] = _angle(rows)
    model["target"] = _target(rows, None if pooled is None else pooled["target"])
    return model


def fit_model(
    rows: Sequence[dict[str, Any]], notes: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The surrogate model of :mod:`needle_gym.envs.surrogate` from recorded frames."""
    pooled = _medium_model(list(rows), None)
    media = {"pooled": pooled}
    for medium in MEDIA:
        mine = [r for r in rows if r["medium"] == medium]
        if mine:
            media[medium] = _medium_model(mine, pooled)
    return {"version": MODEL_VERSION, "length_bins_mm": list(LENGTH_BINS_MM),
            "still_mm": STILL_MM, "outlier_mm": OUTLIER_MM,
            "frames": len(rows), **({"fitted_on": notes} if notes else {}), "media": media}
