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
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from scipy import stats

import needle_gym  # noqa: F401  (registers the environment)
from needle_gym.config import MEDIA
from needle_gym.envs.surrogate import CLASSES, MODEL_VERSION, STILL_MM
from needle_gym.geometry import axis_direction
from needle_gym.progress import ProgressReporter
from needle_gym.registry import make_agent
from needle_gym.seeds import check_split, split_of
from needle_gym.workers import worker_pool

LENGTH_BINS_MM = (0.0, 2.0, 4.0, 6.0, 9.0, 13.0, 20.0)
OUTLIER_MM = 3.0  # a detection this far from the visible point is an outlier (a false line)
MAX_OUTLIERS = 200
MIN_CELL = 8  # fewer frames in a cell: the pooled media's value
RECORD_SEED = 500_000  # the fit's frames come from the train split (needle_gym.seeds)
MIN_ERRORS = 60  # fewer detections in a length bin: its errors are the kind's overall fit
MAX_DEVIATIONS = 400  # still frames' recorded deviations kept in the model, evenly spread
# the tip's along-shaft bias shifts with the insertion angle (image loop: median -0.003 mm at
# 20-40 deg, +0.04 mm at 50-60): bins of the angle, one shift each
ANGLE_BINS_DEG = (0.0, 25.0, 35.0, 45.0, 52.5)
# the target's errors per bin of the gap along the shaft from the true tip to the true target
# (mm; negative: the tip is past it): with the needle in the lesion its echo drags the seen
# centre back towards the entry (image loop, PD in `default`: up to 0.85 mm)
GAP_BINS_MM = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0)
# frames.csv columns the version 3 fit needs that older recordings lack
FRAME_COLUMNS_SINCE_V3 = ("angle_deg", "target_covered")
# the levels at which the target's error quantiles are kept (the tails are heavy and one-sided)
QUANTILE_LEVELS = (0.005, 0.01, 0.025, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95,
                   0.975, 0.99, 0.995)  # fmt: skip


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
            "angle_deg": float(params["insertion_angle_deg"]),
            "tip_x_mm": float(tip[0]), "tip_y_mm": float(tip[1]),
            "target_x_mm": float(tgt[0]), "target_y_mm": float(tgt[1]),
            "detected": bool(loc["detected"]), "along_mm": along, "across_mm": across,
            "angle_error_deg": angle_err, "target_detected": bool(target["detected"]),
            "target_covered": bool(target["covered"]),
            "target_dx_mm": dx, "target_dy_mm": dy}  # fmt: skip


def record_frames(
    scenarios: Sequence[str], episodes: int, seed: int = 0, progress: bool = True,
    exploration: float = 0.15, workers: int = 1,
) -> list[dict[str, Any]]:
    """Image-loop frames of a PD controller with Gaussian action noise, in each scenario.

    ``workers`` > 1 records the scenarios in that many processes; the frames are the same as
    one process records (each scenario's seeds depend only on its place in ``scenarios``)."""
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    jobs = [(k, name, episodes, seed, exploration) for k, name in enumerate(scenarios)]
    bar = ProgressReporter(len(scenarios) * episodes, desc="recording", unit="episodes",
                           disable=not progress)  # fmt: skip
    if workers == 1 or len(jobs) == 1:
        per_scenario = [_record_scenario(*job, bar=bar) for job in jobs]
    else:

        with worker_pool(min(workers, len(jobs))) as pool:
            futures = [pool.submit(_record_scenario, *job) for job in jobs]
            per_scenario = []
            for future in futures:  # in order: the rows come out as one process writes them
                per_scenario.append(future.result())
                bar.advance(episodes)
    bar.close()
    rows = [row for scenario_rows in per_scenario for row in scenario_rows]
    add_motion(rows)
    return rows


def _record_scenario(k: int, name: str, episodes: int, seed: int, exploration: float,
                     bar: ProgressReporter | None = None) -> list[dict[str, Any]]:
    """The frames of ``episodes`` episodes in scenario ``name``, the ``k``-th recorded."""
    env = gym.make("NeedleInsert-v0", scenario=name)
    agent = make_agent("pd", env.unwrapped.base_config.env.control_mode)
    rows: list[dict[str, Any]] = []
    for i in range(episodes):
        episode_seed = RECORD_SEED + 10_000 * seed + 1_000 * k + i
        check_split(split_of(episode_seed), ("train",), "fitting")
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
        if bar is not None:
            bar.advance()
    env.close()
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
        if key in ("detected", "target_detected", "target_covered"):
            return text == "True"
        if key in ("medium", "kind"):
            return text
        return float(text) if text else float("nan")

    with open(path, newline="") as f:
        rows = [{k: value(k, v) for k, v in row.items()} for row in csv.DictReader(f)]
    missing = [k for k in FRAME_COLUMNS_SINCE_V3 if rows and k not in rows[0]]
    if missing:
        raise ValueError(f"{path}: frames recorded before version {MODEL_VERSION} of the model "
                         f"(no {', '.join(missing)} column): record them again with needle-gym "
                         "fit-surrogate")  # fmt: skip
    return rows


# ----------------------------------------------------------------------------- fitting


def bins_of(edges: Sequence[float], values: Any) -> np.ndarray:
    """The bin of each value among sorted lower ``edges`` (clamped to the first and last): the
    length, angle and gap bins of the model (the sensor's ``_bin_of`` for one value)."""
    return np.clip(np.searchsorted(edges, values, side="right") - 1, 0, len(edges) - 1)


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
    length = bins_of(LENGTH_BINS_MM, [r["length_mm"] for r in rows])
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
    out["along_shift_by_angle"] = _along_shift_by_angle(rows, fits["along"], out["by_length"])
    return out


def _along_shift_by_angle(rows, along: dict[str, float],
                          by_length: list[dict[str, Any] | None]) -> list[float]:  # fmt: skip
    """Per insertion-angle bin, the median of the inlier along errors less their length bin's
    bias (the kind's where the bin is sparse): 0 where the bin has fewer than MIN_ERRORS."""
    det = [r for r in rows if r["detected"]]
    e = np.array([[r["along_mm"], r["across_mm"]] for r in det], dtype=float).reshape(-1, 2)
    inlier = np.linalg.norm(e, axis=1) <= OUTLIER_MM
    lengths = bins_of(LENGTH_BINS_MM, [r["length_mm"] for r in det])
    bias = np.array([(by_length[b] or {"along": along})["along"]["bias"] for b in lengths])
    angle = np.array([r.get("angle_deg", np.nan) for r in det], dtype=float)
    where = bins_of(ANGLE_BINS_DEG, angle)
    residual = e[:, 0] - bias
    shifts = []
    for b in range(len(ANGLE_BINS_DEG)):
        x = residual[inlier & (where == b) & np.isfinite(angle)]
        shifts.append(round(float(np.median(x)), 4) if len(x) >= MIN_ERRORS else 0.0)
    return shifts


def _errors_by_length(rows) -> list[dict[str, Any] | None]:
    """Per visible-length bin, the inlier errors' split Student-t fits (along, across), or None
    for a sparse bin: a short shaft's tip is found further past its end (about 0.26 mm at the
    84th percentile with 4-6 mm showing, 0.03 mm beyond 13 mm)."""
    det = [r for r in rows if r["detected"]]
    e = np.array([[r["along_mm"], r["across_mm"]] for r in det], dtype=float).reshape(-1, 2)
    where = bins_of(LENGTH_BINS_MM, [r["length_mm"] for r in det])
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


def target_axes(row: dict[str, Any]) -> dict[str, float]:
    """The target's error in the shaft's frame (along, across; NaN when not detected) and the
    gap along the shaft from the true tip to the true target (negative: the tip is past it)."""
    u_x, u_y = axis_direction(row["angle_deg"])
    dx, dy = row["target_dx_mm"], row["target_dy_mm"]
    to_target = (row["target_x_mm"] - row["tip_x_mm"], row["target_y_mm"] - row["tip_y_mm"])
    gap = to_target[0] * u_x + to_target[1] * u_y
    return {"target_along_mm": dx * u_x + dy * u_y, "target_across_mm": -dx * u_y + dy * u_x,
            "gap_mm": gap}  # fmt: skip


def _quantiles(e: np.ndarray) -> dict[str, list[float]]:
    """The (along, across) errors' quantiles at :data:`QUANTILE_LEVELS`."""
    return {f"{name}_q": np.quantile(e[:, j], QUANTILE_LEVELS).round(4).tolist()
            for j, name in enumerate(("along", "across"))}  # fmt: skip


def _normal_scores(e: np.ndarray, bins: np.ndarray, cells: Sequence[dict[str, Any]]) -> np.ndarray:
    """Each error's normal score through its gap bin's quantiles (the sensor's map, inverted)."""
    p = np.full(e.shape, np.nan)
    for b in np.unique(bins):
        at = bins == b
        for j, name in enumerate(("along", "across")):
            p[at, j] = np.interp(e[at, j], cells[b][f"{name}_q"], QUANTILE_LEVELS)
    return stats.norm.ppf(np.clip(p, QUANTILE_LEVELS[0], QUANTILE_LEVELS[-1]))


def _target(rows, pooled: dict[str, Any] | None) -> dict[str, Any]:
    """The target detector in the shaft's frame: its detection rate and its centre's error
    quantiles, overall and per gap bin (:data:`GAP_BINS_MM`; a bin with fewer than
    :data:`MIN_ERRORS` frames or detections takes the overall ones), their frame-to-frame
    correlation in normal scores, and the still frames' chain and deviations. Frames where the
    needle covered the tracked target are left out: there "not detected" is the detector's
    rule, which the surrogate applies itself."""
    rows = [r for r in rows if not r["target_covered"]]
    det = np.array([r["target_detected"] for r in rows], dtype=bool)
    e = np.array([[r["target_along_mm"], r["target_across_mm"]] for r in rows],
                 dtype=float).reshape(-1, 2)  # fmt: skip
    inlier = det & (np.linalg.norm(np.nan_to_num(e, nan=np.inf), axis=1) < OUTLIER_MM)
    still = _still(rows, "target_detected", ("target_along_mm", "target_across_mm"),
                   None if pooled is None else pooled.get("still"))  # fmt: skip
    p_detect = float(det.mean()) if det.size else 0.0
    if inlier.sum() < MIN_CELL:  # too few: the pooled media's errors, or a wide guess
        guess = {"along_q": (0.3 * stats.norm.ppf(QUANTILE_LEVELS)).round(4).tolist()}
        guess["across_q"] = guess["along_q"]
        base = pooled or {**guess, "rho": 0.0, "by_gap": [None] * len(GAP_BINS_MM)}
        return {**{k: base[k] for k in ("along_q", "across_q", "rho", "by_gap")},
                "p_detect": p_detect, "still": still}  # fmt: skip
    overall = _quantiles(e[inlier])
    where = bins_of(GAP_BINS_MM, [r["gap_mm"] for r in rows])
    by_gap: list[dict[str, Any] | None] = []
    for b in range(len(GAP_BINS_MM)):
        frames, errors = where == b, e[inlier & (where == b)]
        if frames.sum() < MIN_ERRORS:
            by_gap.append(None)
            continue
        cell = {"p_detect": float(det[frames].mean())}
        by_gap.append({**cell, **(_quantiles(errors) if len(errors) >= MIN_ERRORS else overall)})
    cells = [cell or overall for cell in by_gap]
    return {"p_detect": p_detect, **overall, "rho": _target_rho(rows, e, inlier, where, cells),
            "by_gap": by_gap, "still": still}  # fmt: skip


def _target_rho(rows, e: np.ndarray, inlier: np.ndarray, bins: np.ndarray, cells) -> float:
    """The lag-1 correlation of consecutive inlier errors' normal scores (both axes), over the
    frames that moved."""
    now = np.array([i for i in range(1, len(rows))
                    if rows[i]["episode"] == rows[i - 1]["episode"] and inlier[i]
                    and inlier[i - 1] and rows[i].get("motion_mm", math.inf) >= STILL_MM],
                   dtype=int)  # fmt: skip
    if now.size == 0:
        return 0.0
    z_now = _normal_scores(e[now], bins[now], cells)
    z_before = _normal_scores(e[now - 1], bins[now - 1], cells)
    return _correlation(list(zip(z_before.ravel(), z_now.ravel(), strict=True)), 0.0)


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
                                           "outliers", "by_length", "along_shift_by_angle")} \
                if base else {"along": unit, "across": unit, "rho": 0.5, "outlier_rate": 0.0,
                              "outliers": [], "by_length": [None] * len(LENGTH_BINS_MM),
                              "along_shift_by_angle": [0.0] * len(ANGLE_BINS_DEG)}  # fmt: skip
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
    rows = [{**r, **target_axes(r)} for r in rows]
    pooled = _medium_model(rows, None)
    media = {"pooled": pooled}
    for medium in MEDIA:
        mine = [r for r in rows if r["medium"] == medium]
        if mine:
            media[medium] = _medium_model(mine, pooled)
    return {"version": MODEL_VERSION, "length_bins_mm": list(LENGTH_BINS_MM),
            "angle_bins_deg": list(ANGLE_BINS_DEG), "gap_bins_mm": list(GAP_BINS_MM),
            "quantile_levels": list(QUANTILE_LEVELS),
            "still_mm": STILL_MM, "outlier_mm": OUTLIER_MM,
            "frames": len(rows), **({"fitted_on": notes} if notes else {}), "media": media}
