"""The localizer on your own frames: image files, folders of them, or a video.

    from needle_gym.pipeline.frames import (
        collect_images, localize_files, read_ground_truth, score)
    from needle_gym.localization import Localizer
    loc = Localizer(mode="fast", pixel_mm=0.08)
    truth = read_ground_truth("ground_truth.csv")
    rows = [f.row for f in localize_files(collect_images(["images/"]), loc, 172.0, truth)]
    summary = score(rows, truth)

Each frame gives one JSON-ready *row*: ``file``, ``detected``, ``tip_px``, ``angle_deg``,
``confidence`` (0 when not detected), ``ms``, and ``reason`` when not detected, ``error_px`` when
scored against a ground truth, ``error`` when the file could not be read. :func:`rows_csv` turns
rows into a CSV (one line a frame, the columns :data:`CSV_COLUMNS`). A video runs through the
bin-packed pipeline (:mod:`needle_gym.pipeline`), its frames named ``file#index``. Bad input
(a missing file, an unreadable video, a malformed CSV) raises :class:`InputError` before any
frame is localized.
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from needle_gym.localization import LocalizationResult, Localizer
from needle_gym.pipeline import make_executor, pack_bins, time_steps
from needle_gym.progress import with_progress

IMAGE_EXT = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm"})
GROUND_TRUTH_COLUMNS = ("image", "tip_x_px", "tip_y_px")
CSV_COLUMNS = ("file", "detected", "tip_x_px", "tip_y_px", "angle_deg", "confidence", "ms",
               "error_px", "reason")
TIMED_VIDEO_FRAMES = 8  # frames spread over a video on which its steps are timed for packing


class InputError(ValueError):
    """A missing or unreadable input: a file, a folder, a video or a ground-truth CSV."""


@dataclass(frozen=True)
class LocalizedFrame:
    """One image file's outcome: the image (None if unreadable), the result, the row."""

    name: str
    image: np.ndarray | None
    result: LocalizationResult | None
    truth_px: np.ndarray | None
    row: dict[str, Any]


def collect_images(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given, and the image files (:data:`IMAGE_EXT`) of folders, sorted by name.

    Raises:
        InputError: a path does not exist.
    """
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise InputError(f"no such file or folder: {raw}")
        if path.is_dir():
            files += sorted(f for f in path.iterdir() if f.suffix.lower() in IMAGE_EXT)
        else:
            files.append(path)
    return files


def read_image(path: str | Path) -> np.ndarray | None:
    """A grey, RGB or RGBA array (OpenCV's BGR turned to RGB), or None if it cannot be decoded."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        return None
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def read_ground_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Tip positions (col, row) in pixels by image file name, from a CSV.

    Args:
        path: a CSV with the columns :data:`GROUND_TRUTH_COLUMNS` (others are ignored).

    Raises:
        InputError: the file is missing, or a column is missing or not a number.
    """
    if not Path(path).is_file():
        raise InputError(f"no such ground-truth file: {path}")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    try:
        return {r["image"]: np.array([float(r["tip_x_px"]), float(r["tip_y_px"])]) for r in rows}
    except (KeyError, TypeError, ValueError) as exc:
        columns = ", ".join(GROUND_TRUTH_COLUMNS)
        raise InputError(f"{path}: expected columns {columns} ({exc})") from exc


def video_frames(path: str | Path) -> Iterator[tuple[str, np.ndarray]]:
    """A video's frames as grey uint8 (what the localizer reads), named ``file#index``.

    Raises:
        InputError: OpenCV cannot open the video.
    """
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"cannot read video: {path}")
    try:
        i = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            yield f"{Path(path).name}#{i:05d}", cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
            i += 1
    finally:
        cap.release()


def result_row(name: str, res: LocalizationResult, ms: float) -> dict[str, Any]:
    """A frame's result as a JSON-ready row (tip and angle rounded, the reason if missed)."""
    row: dict[str, Any] = {"file": name, "detected": bool(res.detected), "tip_px": None,
                           "angle_deg": None, "confidence": round(float(res.confidence), 3),
                           "ms": round(ms, 3)}
    if res.detected:
        row["tip_px"] = [round(float(v), 2) for v in res.tip_px]
        row["angle_deg"] = round(float(res.angle_deg), 3)
    else:
        row["reason"] = res.reason
    return row


def localize_files(files: Iterable[str | Path], localizer: Localizer,
                   reference_angle_deg: float | None = None,
                   truth: Mapping[str, np.ndarray] | None = None) -> Iterator[LocalizedFrame]:
    """Localize image files one by one, timing each, scoring them against ``truth`` if given.

    Args:
        files: image files (see :func:`collect_images`).
        localizer: the localizer.
        reference_angle_deg: the reference insertion angle; None: estimated per frame.
        truth: tip positions by file name (see :func:`read_ground_truth`).

    Yields:
        One :class:`LocalizedFrame` per file, in order; an unreadable file gives a row with
        ``error`` and no result.
    """
    for path in files:
        name = Path(path).name
        img = read_image(path)
        gt = truth.get(name) if truth else None
        if img is None:
            row = {"file": name, "detected": False, "tip_px": None, "angle_deg": None,
                   "confidence": 0.0, "ms": 0.0, "error": "unreadable file"}
            yield LocalizedFrame(name, None, None, gt, row)
            continue
        t0 = time.perf_counter()
        res = localizer.localize(img, reference_angle_deg)
        row = result_row(name, res, (time.perf_counter() - t0) * 1e3)
        if gt is not None and res.detected:
            row["error_px"] = round(float(np.linalg.norm(res.tip_px - gt)), 2)
        yield LocalizedFrame(name, img, res, gt, row)


def localize_video(path: str | Path, localizer: Localizer,
                   reference_angle_deg: float | None = None, n_bins: int = 4,
                   progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """A video through the bin-packed pipeline: a row per frame, in order, and its rate.

    The steps are timed on :data:`TIMED_VIDEO_FRAMES` frames spread over the video (the needle
    moves in it), packed into ``n_bins`` bins, and the frames run through the default executor;
    each row's ``ms`` is the frame's latency (arrival to result).

    Args:
        path: the video file (read with OpenCV).
        localizer: the localizer.
        reference_angle_deg: the reference insertion angle; None: estimated per frame.
        n_bins: bins of the packing (at least 1).
        progress: show a progress bar on stderr.

    Returns:
        The rows, and ``fps`` (frames per second through the pipeline), ``bins`` (the step
        indices of each bin) and ``frames``.

    Raises:
        InputError: the video cannot be read or has no frames.
    """
    if n_bins < 1:
        raise ValueError(f"n_bins must be at least 1, got {n_bins}")
    named = list(video_frames(path))
    if not named:
        raise InputError(f"no frames in video: {path}")
    names, imgs = zip(*named, strict=True)
    start_kwargs = {"reference_angle_deg": reference_angle_deg}
    sample = imgs[:: max(1, len(imgs) // TIMED_VIDEO_FRAMES)]
    timings = time_steps(localizer, sample, start_kwargs=start_kwargs)
    bins = pack_bins([t.mean_ms for t in timings], n_bins)
    rows = []
    t0 = time.perf_counter()
    with make_executor(localizer, bins) as executor:
        stream = executor.process(imgs, start_kwargs=start_kwargs)
        for out in with_progress(stream, desc="video", total=len(imgs), disable=not progress):
            rows.append(result_row(names[out.index], out.result, out.latency_s * 1e3))
    elapsed = time.perf_counter() - t0
    return rows, {"fps": round(len(imgs) / elapsed, 2), "bins": bins, "frames": len(imgs)}


def score(rows: Sequence[Mapping[str, Any]], truth: Mapping[str, Any]) -> dict[str, Any]:
    """Tip error against the ground truth of the rows whose file is in ``truth``.

    Returns:
        ``tip_error_px_median`` and ``tip_error_px_p90`` over the rows with an ``error_px``
        (None if none), ``detected`` and ``total`` (the scored rows).
    """
    scored = [r for r in rows if r["file"] in truth]
    errs = np.array([r["error_px"] for r in scored if "error_px" in r])
    return {
        "tip_error_px_median": round(float(np.median(errs)), 2) if errs.size else None,
        "tip_error_px_p90": round(float(np.percentile(errs, 90)), 2) if errs.size else None,
        "detected": int(sum(r["detected"] for r in scored)),
        "total": len(scored),
    }


def rows_csv(rows: Iterable[Mapping[str, Any]]) -> str:
    """The rows as CSV text: a header of :data:`CSV_COLUMNS`, then one line a frame.

    Missing values are empty; ``reason`` holds the reason a frame was not detected, or the
    error that kept it from being read.
    """
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in rows:
        tip = r.get("tip_px") or (None, None)
        vals = {**r, "tip_x_px": tip[0], "tip_y_px": tip[1], "detected": int(bool(r["detected"])),
                "reason": r.get("reason", r.get("error", ""))}
        writer.writerow(["" if vals.get(c) is None else vals[c] for c in CSV_COLUMNS])
    return out.getvalue()
