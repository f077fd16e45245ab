"""The localizer's accuracy and speed on seeded rendered frames, both modes, all five media.

Frames come from :class:`needle_gym.imaging.UltrasoundRenderer` (a fresh seeded scatterer set
per frame): needles entering from the left (15-45 deg) or the right (135-165 deg), in plane or
misaligned (the shaft leaves the image plane, scored against the visible tip), plus needle-free
frames for the false-positive rate. The localizer gets the true insertion angle as its
reference, as the robot's planned angle in the paper.

    from needle_gym.paper.localizer_accuracy import evaluate, evaluate_prior_path
    report = evaluate(300, seed=0)            # by medium and misaligned, both modes
    report["prior_path"] = evaluate_prior_path(10, 10, seed=0)

A case is a plain dict (JSON-ready) made by :func:`make_case`; a *row* is a case with the
localizer's answer (``detected``, ``tip_px``, ``angle``), the reference angle ``ref``, the
visible tip ``truth_px`` and the frame's ``pixel_mm`` (the geometry config's), as
:func:`stats` reads it. Everything is deterministic in ``(n, seed)`` except the ``ms_*`` keys.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from needle_gym.config import LOCALIZER_MODES, MEDIA, load_config
from needle_gym.geometry import ShaftGeometry, axis_direction
from needle_gym.imaging import RenderTruth, UltrasoundRenderer
from needle_gym.localization import LocalizationResult, Localizer
from needle_gym.localization.plugins import SENSING_LOCALIZERS, LocalizerPrior, make_localizer
from needle_gym.progress import with_progress

KINDS = ("in_plane", "misaligned", "none")
# The needle's entry (mm from the image's left or right edge, and depth) and the margin the
# tip keeps inside the frame.
ENTRY_INSET_MM = (4.0, 3.0)
TIP_MARGIN_MM = 2.0
# Depths (mm along the axis) of the insertions of the prior-path evaluation.
PRIOR_PATH_DEPTHS_MM = (12.0, 36.0)
# The keys of a case copied into a frame record (see frame_record).
RECORD_KEYS = ("i", "medium", "kind", "angle_deg", "insert_mm", "tip_z_mm", "render_seed",
               "detected", "reason")


def make_case(i: int, seed: int) -> dict[str, Any]:
    """The i-th evaluation case; the same ``(i, seed)`` always gives the same case.

    Of every five consecutive cases three are in plane, one misaligned and one needle-free; the
    medium changes every five cases, cycling through :data:`needle_gym.config.MEDIA`.

    Args:
        i: index of the case.
        seed: root seed; case ``i`` draws from ``np.random.default_rng([seed, i])``.

    Returns:
        ``i``, ``medium``, ``kind`` (one of :data:`KINDS`), ``angle_deg`` (insertion angle),
        ``insert_mm`` (length inserted, before clipping to the frame), ``tip_z_mm`` (elevation
        of a misaligned tip) and ``render_seed`` (the renderer's seed).
    """
    rng = np.random.default_rng([seed, i])
    kind = KINDS[0] if i % 5 < 3 else KINDS[1] if i % 5 == 3 else KINDS[2]
    right = bool(rng.integers(2))
    angle = float(rng.uniform(15.0, 45.0))
    return {
        "i": i, "medium": MEDIA[(i // 5) % len(MEDIA)], "kind": kind,
        "angle_deg": 180.0 - angle if right else angle,
        "insert_mm": float(rng.uniform(12.0, 40.0)),
        "tip_z_mm": float(rng.uniform(1.0, 3.0) * rng.choice([-1, 1])),
        "render_seed": int(rng.integers(2**31)),
    }


def render_case(case: Mapping[str, Any]) -> tuple[np.ndarray, RenderTruth, float]:
    """Render the B-mode frame of a case (bit for bit the same for the same case).

    The needle enters near the top-left or top-right corner (by its angle) and its tip stays
    :data:`TIP_MARGIN_MM` inside the frame.

    Args:
        case: a case from :func:`make_case` (``medium``, ``kind``, ``angle_deg``, ``insert_mm``,
            ``tip_z_mm``, ``render_seed``).

    Returns:
        The uint8 frame, the renderer's ground truth and the medium's ``geometry.pixel_mm``.
    """
    cfg = load_config(medium=case["medium"])
    g = cfg.geometry
    width_mm, height_mm = g.image_width_px * g.pixel_mm, g.image_height_px * g.pixel_mm
    d = axis_direction(case["angle_deg"])
    inset_x, inset_y = ENTRY_INSET_MM
    entry = np.array([inset_x if d[0] > 0 else width_mm - inset_x, inset_y])
    limits = [((width_mm - TIP_MARGIN_MM if d[0] > 0 else TIP_MARGIN_MM) - entry[0]) / d[0],
              (height_mm - TIP_MARGIN_MM - entry[1]) / d[1]]
    length = min(case["insert_mm"], *limits)
    tip_xy = entry + length * d
    tip_z = case["tip_z_mm"] if case["kind"] == "misaligned" else 0.0
    shaft = ShaftGeometry(np.r_[entry, 0.0], np.r_[tip_xy, tip_z], cfg.needle.diameter_mm)
    renderer = UltrasoundRenderer(cfg, np.random.default_rng(case["render_seed"]))
    img, truth = renderer.render(shaft=None if case["kind"] == "none" else shaft)
    return img, truth, g.pixel_mm


def case_row(case: Mapping[str, Any], res: LocalizationResult, truth_px: np.ndarray | None,
               pixel_mm: float) -> dict[str, Any]:
    """A case with the localizer's answer on its frame: one row for :func:`stats`.

    Args:
        case: the case (its keys are kept).
        res: the localizer's result.
        truth_px: the visible tip (col, row) in pixels, None when no needle is seen.
        pixel_mm: the frame's pixel spacing (mm/px).
    """
    return {**case, "detected": res.detected, "tip_px": res.tip_px, "angle": res.angle_deg,
            "ref": case["angle_deg"], "truth_px": truth_px, "reason": res.reason,
            "pixel_mm": pixel_mm}


def tip_error_mm(row: Mapping[str, Any]) -> float | None:
    """Distance (mm) from the detected tip to the true tip, None unless both exist."""
    if not row["detected"] or row["truth_px"] is None:
        return None
    diff = np.asarray(row["tip_px"]) - np.asarray(row["truth_px"])
    return float(np.linalg.norm(diff) * row["pixel_mm"])


def stats(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Detection, false positives, tip error (mm) and angle error of one group of frames.

    Args:
        rows: rows as :func:`case_row` makes them: ``kind``, ``detected``, ``tip_px``,
            ``truth_px``, ``angle``, ``ref`` (degrees) and ``pixel_mm``.

    Returns:
        ``frames`` (frames with a visible needle), ``detection_rate``, ``false_positive_rate``
        (over the needle-free frames), ``tip_rmse_mm``, ``tip_median_mm``, ``tip_p95_mm`` and
        ``angle_mae_deg`` (the axis angle error modulo 180 deg), over the detected frames;
        rounded to 4 decimals, None where a group is empty.
    """
    rows = list(rows)
    needle = [r for r in rows if r["kind"] != "none" and r["truth_px"] is not None]
    free = [r for r in rows if r["kind"] == "none"]
    det = [r for r in needle if r["detected"]]
    err = np.array([tip_error_mm(r) for r in det])
    ang = np.array([abs((r["angle"] - r["ref"] + 90.0) % 180.0 - 90.0) for r in det])

    def rnd(x: Any) -> float | None:
        return None if x is None else round(float(x), 4)

    return {
        "frames": len(needle),
        "detection_rate": rnd(len(det) / len(needle)) if needle else None,
        "false_positive_rate": rnd(np.mean([r["detected"] for r in free])) if free else None,
        "tip_rmse_mm": rnd(np.sqrt(np.mean(err**2))) if err.size else None,
        "tip_median_mm": rnd(np.median(err)) if err.size else None,
        "tip_p95_mm": rnd(np.percentile(err, 95)) if err.size else None,
        "angle_mae_deg": rnd(ang.mean()) if ang.size else None,
    }


def frame_record(mode: str, row: Mapping[str, Any]) -> dict[str, Any]:
    """One frame's result as plain JSON: the case, the answer, the tip error in mm."""
    err = tip_error_mm(row)

    def pt(x: Any) -> list[float] | None:
        return None if x is None else [round(float(v), 2) for v in x]

    return {"mode": mode, **{k: row[k] for k in RECORD_KEYS},
            "tip_px": pt(row["tip_px"]), "truth_px": pt(row["truth_px"]), "angle": row["angle"],
            "tip_error_mm": None if err is None else round(err, 4)}


def _group_key(name: str) -> str:
    """The prefix of a localizer's keys in :func:`evaluate`'s output (fast: none)."""
    return "" if name == "fast" else f"{name}_"


# The speed figures: a localizer's time on a frame, apart from the accuracy pass (where it
# ran between renders, and a frame's one timing carried whatever else the machine did then).
TIMING_FRAMES = 50  # the first frames of a run, kept for the timing pass
TIMING_REPEATS = 3  # runs of each localizer on each of them, the fastest counted
TIMING_STATISTIC = (f"median over up to {TIMING_FRAMES} frames of each frame's fastest of "
                    f"{TIMING_REPEATS} runs, one OpenCV thread")  # fmt: skip


def time_per_frame(calls: Mapping[str, Callable[[Any], Any]], frames: Sequence[Any],
                   repeats: int = TIMING_REPEATS) -> dict[str, float]:  # fmt: skip
    """Milliseconds a frame for each of ``calls`` (``name -> call(frame)``): per frame the
    fastest of ``repeats`` runs, the median over ``frames``. The fastest run is the call's own
    cost (a slower one also holds what else ran then); the calls take turns on every frame, so
    that a busy spell of the machine costs them alike. Empty ``frames``: no figures."""
    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    best: dict[str, list[float]] = {name: [] for name in calls}
    for frame in frames:
        for name, call in calls.items():
            runs = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                call(frame)
                runs.append((time.perf_counter() - t0) * 1e3)
            best[name].append(min(runs))
    return {name: round(float(np.median(v)), 3) for name, v in best.items() if v}


def evaluate(n: int, seed: int, records: list[dict[str, Any]] | None = None,
             progress: bool = True,
             localizers: Sequence[Any] = LOCALIZER_MODES) -> dict[str, Any]:  # fmt: skip
    """Localizers (both Gabor modes by default) on the ``n`` seeded frames
    ``make_case(0..n-1, seed)``.

    Args:
        n: number of frames (at least 1).
        seed: root seed of the cases.
        records: if given, every frame's :func:`frame_record` (every localizer) is appended.
        progress: show a progress bar on stderr.
        localizers: names (``fast``, ``faithful``, ``hough``, ``module:Class``; see
            :mod:`needle_gym.localization.plugins`), each given the true insertion angle as
            its planned angle and no previous detection.

    Returns:
        ``n_frames``, ``seed``; per localizer ``<name>_by_medium`` (in-plane and needle-free
        frames, one :func:`stats` per medium), ``<name>_misaligned`` and
        ``ms_per_frame_<name>`` (:func:`time_per_frame` on the first frames, after a warm-up
        call; ``timing`` says how); the fast mode's keys have no prefix (``by_medium``,
        ``misaligned``);
        ``fast_speedup`` when both Gabor modes ran.

    Raises:
        ValueError: ``oracle`` or ``surrogate`` (they localize no frame), or a bad name.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    names = [str(x) for x in localizers]
    for name in names:
        if name in SENSING_LOCALIZERS:
            raise ValueError(f"localizer {name!r} localizes no frame: it is an env.sensing mode")
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"localizers={names!r}: expected distinct names, at least one")
    cv2.setNumThreads(1)  # timings of one thread, as the env runs its stages
    plugins = {name: make_localizer(name) for name in names}
    for loc in plugins.values():  # a first call's one-off costs (a session's first run) are
        loc.localize(np.zeros((480, 640), np.uint8), 0.1, LocalizerPrior())  # no frame's
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    timed: list[tuple[np.ndarray, float, LocalizerPrior]] = []
    cases = [make_case(i, seed) for i in range(n)]
    for case in with_progress(cases, desc="evaluate", disable=not progress):
        img, truth, pixel_mm = render_case(case)
        target = truth.visible_tip_px if case["kind"] != "none" else None
        prior = LocalizerPrior(planned_angle_deg=case["angle_deg"])
        for name, loc in plugins.items():
            rows[name].append(case_row(case, loc.localize(img, pixel_mm, prior), target,
                                       pixel_mm))  # fmt: skip
        if len(timed) < TIMING_FRAMES:
            timed.append((img, pixel_mm, prior))
    if records is not None:
        records.extend(frame_record(name, r) for name in rows for r in rows[name])
    out: dict[str, Any] = {"n_frames": n, "seed": seed}
    for name in names:
        key = _group_key(name)
        plane = [r for r in rows[name] if r["kind"] in ("in_plane", "none")]
        out[f"{key}by_medium"] = {m: stats(r for r in plane if r["medium"] == m) for m in MEDIA}
        out[f"{key}misaligned"] = stats(r for r in rows[name] if r["kind"] == "misaligned")
    calls = {name: (lambda frame, loc=loc: loc.localize(*frame)) for name, loc in plugins.items()}
    for name, ms in time_per_frame(calls, timed).items():
        out[f"ms_per_frame_{name}"] = ms
    out["timing"] = TIMING_STATISTIC
    if "fast" in names and "faithful" in names:
        out["fast_speedup"] = round(out["ms_per_frame_faithful"] / out["ms_per_frame_fast"], 3)
    return out


def _with_prior(loc: Localizer, img: np.ndarray, angle_deg: float,
                prior: LocalizationResult | None) -> tuple[Any, LocalizationResult]:
    """The fast mode's stages on ``img`` with ``prior``: ``(state, result)``."""
    state = loc.start(img, angle_deg, prior)
    for _, step in loc.steps():
        step(state)
    return state, loc.finish(state)


def evaluate_prior_path(n_sequences: int, n_steps: int, seed: int,
                        progress: bool = True) -> dict[str, Any]:
    """The fast mode along seeded insertions, each frame given the previous result as prior.

    Insertion ``k`` is case ``make_case(5 k, seed + 1)`` in plane, its needle advancing over
    ``n_steps`` frames in the same tissue, as the environment sees it. Each frame is localized
    twice: without a prior, and with the previous frame's result (when detected) as ``prior``.

    Args:
        n_sequences: number of insertions.
        n_steps: frames per insertion (at least 2).
        seed: root seed (the cases use ``seed + 1``).
        progress: show a progress bar on stderr.

    Returns:
        :func:`stats` of the frames localized with the prior, ``band_rate`` (the fraction of
        frames whose stage 1 ran in the prior's band), ``ms_per_frame_fast_prior`` and
        ``ms_per_frame_fast_no_prior`` (on the same frames: per frame the fastest of
        :data:`TIMING_REPEATS` runs, the median over the frames; ``timing`` says so).
    """
    if n_steps < 2:
        raise ValueError(f"n_steps must be at least 2, got {n_steps}")
    cv2.setNumThreads(1)
    rows, ms = [], {"prior": [], "no_prior": []}
    banded = 0
    for k in with_progress(range(n_sequences), desc="prior path", disable=not progress):
        base = {**make_case(5 * k, seed + 1), "kind": "in_plane"}
        pixel_mm = load_config(medium=base["medium"]).geometry.pixel_mm
        loc, prior = Localizer(mode="fast", pixel_mm=pixel_mm), None
        for depth in np.linspace(*PRIOR_PATH_DEPTHS_MM, n_steps):
            case = {**base, "insert_mm": float(depth)}
            img, truth, pixel_mm = render_case(case)
            angle = float(case["angle_deg"])
            calls = {"no_prior": lambda f, loc=loc, a=angle: loc.localize(f, a),
                     "prior": lambda f, loc=loc, a=angle, p=prior: _with_prior(loc, f, a, p)}
            for name, t in time_per_frame(calls, [img]).items():
                ms[name].append(t)
            state, res = _with_prior(loc, img, angle, prior)
            banded += bool(state.band)
            rows.append(case_row(case, res, truth.visible_tip_px, pixel_mm))
            prior = res if res.detected else None
    out = stats(rows)
    out["band_rate"] = round(banded / max(1, len(rows)), 4)
    out["ms_per_frame_fast_prior"] = round(float(np.median(ms["prior"])), 3)
    out["ms_per_frame_fast_no_prior"] = round(float(np.median(ms["no_prior"])), 3)
    out["timing"] = TIMING_STATISTIC.replace(f"up to {TIMING_FRAMES}", "all")
    return out
