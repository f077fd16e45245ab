"""Training the CNN localizer from its config (``needle-gym train-localizer``).

    summary = train(load_train_config(), out_dir=Path("runs/cnn"))   # weights into the package

The frames are rendered first (:mod:`.cnn_data`; ``budget.workers`` spawned processes of one
thread each), the training frames from the ``train`` split, the validation frames from
``tune``. Training is seeded (``seeds.torch_seed``: initial weights, batch order, the flips
that double the frames) and runs on ``budget.threads`` torch threads. Every epoch is validated
with the read-out the plug-in uses (:func:`needle_gym.localization.cnn.read_out`); the curve is
plotted; the weights and their metadata (config hash, code version, frames, wall time, the
final validation figures) are written atomically.
"""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from needle_gym import __version__
from needle_gym.config import config_dir, read_yaml
from needle_gym.io import atomic_savefig, atomic_write
from needle_gym.localization.cnn import (
    DEFAULT_ARCH,
    DEFAULT_REFINER,
    META_FILE,
    WEIGHTS_FILE,
    build_net,
    build_refiner,
    encode_angle,
    export_onnx,
    parameter_count,
    read_out,
    require_torch,
    standardize,
    subpixel_peak,
    to_cells,
)
from needle_gym.localization.cnn_data import Sample, make_samples, sample_seeds, tip_label
from needle_gym.progress import with_progress
from needle_gym.workers import worker_pool

TIP_SIGMA_CELLS = 1.0  # the tip target's Gaussian (heat-map cells)
SHAFT_SIGMA_CELLS = 0.8  # the shaft band's half width
TIP_PEAK_WEIGHT = 30.0  # extra loss weight where the tip target is high (the peak is small)
SHAFT_WEIGHT = 5.0
CHUNK = 16  # frames a worker renders per task
REFINER_SIGMA_PX = 1.0  # the refiner's tip target (crop px)
REFINER_PEAK_WEIGHT = 30.0


def config_path() -> Path:
    """The shipped training config."""
    return config_dir() / "localizer" / "cnn.yaml"


def load_train_config(path: str | Path | None = None, **budget: Any) -> dict[str, Any]:
    """The training config (default: the shipped one), with ``budget`` keys (``frames``,
    ``epochs``, ...) replaced where given (not None).

    Raises:
        ValueError: a missing section, or an unknown budget key.
    """
    path = Path(path) if path is not None else config_path()
    cfg = read_yaml(path)
    if "base" in cfg:  # a variant: its sections over the base config's
        base = Path(cfg.pop("base"))
        cfg = {**read_yaml(base if base.is_absolute() else path.parent / base), **cfg}
    for section in ("seeds", "network", "budget", "data"):
        if not isinstance(cfg.get(section), Mapping):
            raise ValueError(f"{path}: section {section!r} missing")
    tip_label(cfg["data"])  # a bad value fails here, before any frame is rendered
    for key, value in budget.items():
        if key not in cfg["budget"]:
            raise ValueError(f"budget key {key!r}: expected one of {', '.join(cfg['budget'])}")
        if value is not None:
            cfg["budget"][key] = value
    return cfg


def config_hash(cfg: Mapping[str, Any]) -> str:
    """A short hash of the config (canonical JSON): which config made a set of weights."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()[:16]


def code_version() -> str:
    """The package version and, in a git checkout, the commit (``+dirty`` when changed)."""
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10, check=True).stdout
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain"],
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return __version__
    return f"{__version__}+{sha.strip()}{'.dirty' if dirty else ''}"


def render_frames(seeds: Sequence[int], data: Mapping[str, Any], size: tuple[int, int],
                  workers: int, desc: str, refiner: Mapping[str, Any] | None = None,
                  resize: str = "area") -> list[Sample]:  # fmt: skip
    """:func:`~.cnn_data.make_sample` for every seed, in order, on ``workers`` processes (one
    thread each; 1: in this process)."""
    chunks = [list(seeds[i:i + CHUNK]) for i in range(0, len(seeds), CHUNK)]
    out: list[Sample] = []
    ref = dict(refiner) if refiner else None
    if workers <= 1:
        for chunk in with_progress(chunks, desc=desc, unit="chunks"):
            out += make_samples(chunk, data, size, ref, resize)
        return out
    with worker_pool(workers) as pool:
        futures = [pool.submit(make_samples, c, dict(data), size, ref, resize) for c in chunks]
        for f in with_progress(futures, desc=desc, unit="chunks"):
            out += f.result()
    return out


def _gauss_maps(samples: Sequence[Sample], shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """The tip and shaft targets (N, 2, h, w) and the loss weights of both."""
    h, w = shape
    stride = samples[0].image.shape[1] // w if len(samples) else 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    target = np.zeros((len(samples), 2, h, w), np.float32)
    for k, s in enumerate(samples):
        if not s.present:
            continue
        tx, ty = to_cells(s.tip, stride)
        target[k, 0] = np.exp(-((xx - tx) ** 2 + (yy - ty) ** 2) / (2 * TIP_SIGMA_CELLS**2))
        a, b = to_cells(s.segment[0], stride), to_cells(s.segment[1], stride)
        ab = b - a
        t = np.clip(((xx - a[0]) * ab[0] + (yy - a[1]) * ab[1]) / max(ab @ ab, 1e-9), 0, 1)
        d2 = (xx - a[0] - t * ab[0]) ** 2 + (yy - a[1] - t * ab[1]) ** 2
        target[k, 1] = np.exp(-d2 / (2 * SHAFT_SIGMA_CELLS**2))
    weight = np.ones_like(target)
    weight[:, 0] += TIP_PEAK_WEIGHT * target[:, 0]
    weight[:, 1] += SHAFT_WEIGHT * target[:, 1]
    return target, weight


def mirror(samples: Sequence[Sample], flip_x: np.ndarray, flip_y: np.ndarray) -> list[Sample]:
    """The samples mirrored left-right and/or flipped up-down where asked (labels follow)."""
    out = []
    for s, fx, fy in zip(samples, flip_x, flip_y, strict=True):
        img, tip, seg, ang = s.image, s.tip.copy(), s.segment.copy(), s.angle_deg
        h, w = img.shape
        if fx:
            img, tip[0], seg[:, 0], ang = img[:, ::-1], w - 1 - tip[0], w - 1 - seg[:, 0], 180 - ang
        if fy:
            img, tip[1], seg[:, 1], ang = img[::-1], h - 1 - tip[1], h - 1 - seg[:, 1], -ang
        out.append(Sample(np.ascontiguousarray(img), s.present, tip, seg, float(ang % 360.0),
                          s.mm_per_px, s.kind, s.seed))  # fmt: skip
    return out


def batch_tensors(samples: Sequence[Sample], heat_shape: tuple[int, int]) -> dict[str, Any]:
    """The network's inputs and every target of a batch, as torch tensors."""
    torch = require_torch()
    target, weight = _gauss_maps(samples, heat_shape)
    present = np.array([s.present for s in samples], np.float32)
    codes = np.stack([encode_angle(s.angle_deg) if s.present else np.zeros(4, np.float32)
                      for s in samples])  # fmt: skip
    x = standardize(np.stack([s.image for s in samples]))[:, None]
    return {k: torch.from_numpy(v) for k, v in (("x", x), ("target", target), ("weight", weight),
                                                ("present", present), ("code", codes))}


def loss_terms(net: Any, b: Mapping[str, Any]) -> dict[str, Any]:
    """The loss of a batch and its parts (tip and shaft maps, presence, direction)."""
    torch = require_torch()
    f = torch.nn.functional
    maps, present, code = net(b["x"])
    heat = f.binary_cross_entropy_with_logits(maps, b["target"], weight=b["weight"],
                                              reduction="none")  # fmt: skip
    tip = heat[:, 0].mean()
    shaft = heat[:, 1].mean()
    pres = f.binary_cross_entropy_with_logits(present, b["present"])
    n = b["present"].sum().clamp(min=1.0)
    direction = (((code - b["code"]) ** 2).sum(dim=1) * b["present"]).sum() / n
    total = 10.0 * tip + shaft + pres + 0.5 * direction
    return {"loss": total, "tip": tip, "shaft": shaft, "presence": pres, "direction": direction}


def validate(net: Any, samples: Sequence[Sample], heat_shape: tuple[int, int],
             batch: int) -> dict[str, Any]:  # fmt: skip
    """The loss and the plug-in's figures on validation frames: detection and false-positive
    rates, tip error (mm; median, p95), axis angle error (deg, mean)."""
    torch = require_torch()
    net.eval()
    losses, rows = [], []
    with torch.inference_mode():
        for i in range(0, len(samples), batch):
            part = samples[i:i + batch]
            b = batch_tensors(part, heat_shape)
            losses.append(float(loss_terms(net, b)["loss"]) * len(part))
            maps, present, code = net(b["x"])
            for s, m, p, c in zip(part, maps.numpy(), present.numpy(), code.numpy(), strict=True):
                stride = s.image.shape[1] // m.shape[-1]
                rows.append((s, read_out(m, float(p), c, stride=stride)))
    net.train()
    hits = [(s, r) for s, r in rows if s.present and r.tip_in is not None]
    err = np.array([np.linalg.norm(r.tip_in - s.tip) * s.mm_per_px for s, r in hits])
    ang = np.array([abs((r.angle_deg - s.angle_deg + 90.0) % 180.0 - 90.0) for s, r in hits])
    needle = sum(s.present for s, _ in rows)
    free = [r for s, r in rows if not s.present]

    def rnd(v: Any) -> float | None:
        return None if v is None else round(float(v), 4)

    return {
        "loss": rnd(sum(losses) / max(len(samples), 1)),
        "detection_rate": rnd(len(hits) / needle) if needle else None,
        "false_positive_rate": rnd(np.mean([r.tip_in is not None for r in free])) if free else None,
        "tip_median_mm": rnd(np.median(err)) if err.size else None,
        "tip_p95_mm": rnd(np.percentile(err, 95)) if err.size else None,
        "angle_mae_deg": rnd(ang.mean()) if ang.size else None,
    }


def plot_curve(history: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """The training curve: train and validation loss, and the validation tip error."""
    epochs = [h["epoch"] for h in history]
    fig = Figure(figsize=(9, 3.5))
    ax = fig.subplots(1, 2)
    ax[0].plot(epochs, [h["train_loss"] for h in history], "o-", label="train")
    ax[0].plot(epochs, [h["val"]["loss"] for h in history], "s-", label="validation (tune)")
    ax[0].set(xlabel="epoch", ylabel="loss", yscale="log", title="loss")
    ax[0].legend()
    tip = [np.nan if h["val"]["tip_median_mm"] is None else h["val"]["tip_median_mm"]
           for h in history]  # fmt: skip
    det = [np.nan if h["val"]["detection_rate"] is None else h["val"]["detection_rate"]
           for h in history]  # fmt: skip
    ax[1].plot(epochs, tip, "o-", color="C2", label="tip median (mm)")
    ax[1].set(xlabel="epoch", ylabel="tip median (mm)", title="validation")
    twin = ax[1].twinx()
    twin.plot(epochs, det, "s--", color="C3", label="detection rate")
    twin.set(ylabel="detection rate", ylim=(0, 1.02))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, path, dpi=110)
    return path


def refiner_batch(samples: Sequence[Sample], flip: np.ndarray) -> dict[str, Any]:
    """The refiner's crops, their tip targets and loss weights, flipped across the shaft's
    axis where ``flip`` says (the crop's +x stays the shaft's direction)."""
    torch = require_torch()
    side = samples[0].crop.shape[0]
    yy, xx = np.mgrid[0:side, 0:side].astype(np.float32)
    crops, target = [], np.zeros((len(samples), side, side), np.float32)
    for k, (s, f) in enumerate(zip(samples, flip, strict=True)):
        tx, ty = s.crop_tip[0], (side - 1 - s.crop_tip[1]) if f else s.crop_tip[1]
        crops.append(s.crop[::-1] if f else s.crop)
        target[k] = np.exp(-((xx - tx) ** 2 + (yy - ty) ** 2) / (2 * REFINER_SIGMA_PX**2))
    weight = 1.0 + REFINER_PEAK_WEIGHT * target
    x = standardize(np.stack(crops))[:, None]
    return {"x": torch.from_numpy(x), "target": torch.from_numpy(target),
            "weight": torch.from_numpy(weight)}  # fmt: skip


def validate_refiner(refiner: Any, samples: Sequence[Sample], mm_per_px: float,
                     batch: int) -> dict[str, Any]:  # fmt: skip
    """The refiner's tip error (mm) on validation crops, beside the jittered centre's."""
    torch = require_torch()
    refiner.eval()
    err, start = [], []
    with torch.inference_mode():
        for i in range(0, len(samples), batch):
            part = samples[i:i + batch]
            b = refiner_batch(part, np.zeros(len(part), bool))
            heat = torch.sigmoid(refiner(b["x"])).numpy()
            for s, h in zip(part, heat, strict=True):
                cx, cy, _ = subpixel_peak(h)
                err.append(np.hypot(cx - s.crop_tip[0], cy - s.crop_tip[1]) * mm_per_px)
                c = (h.shape[0] - 1) / 2.0
                start.append(np.hypot(c - s.crop_tip[0], c - s.crop_tip[1]) * mm_per_px)
    refiner.train()
    return {"refined_tip_median_mm": round(float(np.median(err)), 4) if err else None,
            "refined_tip_p95_mm": round(float(np.percentile(err, 95)), 4) if err else None,
            "start_tip_median_mm": round(float(np.median(start)), 4) if start else None}


def train_refiner(cfg: Mapping[str, Any], train_set: Sequence[Sample],
                  val_set: Sequence[Sample], rng: np.random.Generator,
                  log: Callable[[str], None]) -> tuple[Any, list[dict[str, Any]]]:  # fmt: skip
    """The refiner trained on the crops of ``train_set`` (``cfg["refiner"]``: its size, widths
    and budget), validated on those of ``val_set`` each epoch."""
    torch = require_torch()
    rc = {**DEFAULT_REFINER, **cfg["refiner"]}
    crops = [s for s in train_set if s.crop is not None]
    val = [s for s in val_set if s.crop is not None]
    refiner = build_refiner(rc)
    epochs, batch = int(rc["epochs"]), int(rc["batch"])
    steps = epochs * max(1, -(-len(crops) // batch))
    opt = torch.optim.AdamW(refiner.parameters(), lr=float(rc["lr"]), weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=float(rc["lr"]), total_steps=steps,
                                                pct_start=0.15)  # fmt: skip
    f = torch.nn.functional
    history = []
    refiner.train()
    for epoch in range(1, epochs + 1):
        order, flips = rng.permutation(len(crops)), rng.random(len(crops)) < 0.5
        total = 0.0
        for i in with_progress(range(0, len(order), batch), desc=f"refiner {epoch}/{epochs}",
                               unit="batches"):  # fmt: skip
            idx = order[i:i + batch]
            b = refiner_batch([crops[j] for j in idx], flips[idx])
            loss = f.binary_cross_entropy_with_logits(refiner(b["x"]), b["target"],
                                                      weight=b["weight"])  # fmt: skip
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        v = validate_refiner(refiner, val, float(rc["mm_per_px"]), batch)
        history.append({"epoch": epoch, "train_loss": round(total / max(len(crops), 1), 5),
                        "val": v})  # fmt: skip
        log(f"refiner epoch {epoch}: train loss {history[-1]['train_loss']}, validation {v}")
    refiner.eval()
    return refiner, history


def write_weights(net: Any, meta: Mapping[str, Any], weights: Path, meta_path: Path,
                  refiner: Any = None) -> None:  # fmt: skip
    """The state dict(s) and their metadata, each written atomically (the metadata last)."""
    torch = require_torch()
    buf = io.BytesIO()
    state = net.state_dict() if refiner is None else {"net": net.state_dict(),
                                                      "refiner": refiner.state_dict()}
    torch.save(state, buf)
    atomic_write(weights, buf.getvalue())
    atomic_write(meta_path, json.dumps(dict(meta), indent=1) + "\n")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def train(cfg: Mapping[str, Any], out_dir: Path, weights: Path = WEIGHTS_FILE,
          meta_path: Path = META_FILE, train_split: str = "train",
          log: Callable[[str], None] = _log) -> dict[str, Any]:  # fmt: skip
    """Train from ``cfg`` (:func:`load_train_config`); returns the summary.

    Writes the curve (``training_curve.png``) and ``history.json`` into ``out_dir``, the weights
    and their metadata to ``weights`` and ``meta_path``.

    Raises:
        ValueError: ``train_split`` is not ``train`` (the tune split validates, the test split
            is for the reported evaluation only).
    """
    if train_split != "train":
        sample_seeds(train_split, 0, 0)  # the test split is refused here, with its reason
        raise ValueError(f"split={train_split!r}: training runs on train; tune validates it")
    torch = require_torch()
    t0 = time.perf_counter()
    b, seeds = cfg["budget"], cfg["seeds"]
    arch = {**DEFAULT_ARCH, **cfg["network"]}
    size = (int(arch["input_wh"][0]), int(arch["input_wh"][1]))
    stride = int(arch["maps_stride"])
    heat_shape = (size[1] // stride, size[0] // stride)
    torch.manual_seed(int(seeds["torch_seed"]))
    torch.set_num_threads(int(b["threads"]))
    rng = np.random.default_rng(int(seeds["torch_seed"]))
    train_seeds = sample_seeds(train_split, int(seeds["train_block"]), int(b["frames"]))
    val_seeds = sample_seeds("tune", int(seeds["val_block"]), int(b["val_frames"]))
    workers = int(b["workers"])
    refiner_cfg = cfg.get("refiner")
    net = build_net(arch)  # a bad architecture fails here, before the frames are rendered
    train_set = render_frames(train_seeds, cfg["data"], size, workers, "render train frames",
                              refiner_cfg, arch["resize"])  # fmt: skip
    val_set = render_frames(val_seeds, cfg["data"], size, workers, "render validation frames",
                            refiner_cfg, arch["resize"])  # fmt: skip
    t_render = time.perf_counter() - t0
    log(f"rendered {len(train_set)} + {len(val_set)} frames in {t_render:.0f} s")
    epochs, batch = int(b["epochs"]), int(b["batch"])
    steps = epochs * max(1, -(-len(train_set) // batch))
    opt = torch.optim.AdamW(net.parameters(), lr=float(b["lr"]),
                            weight_decay=float(b["weight_decay"]))  # fmt: skip
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=float(b["lr"]), total_steps=steps,
                                                pct_start=0.15)  # fmt: skip
    history: list[dict[str, Any]] = []
    net.train()
    for epoch in range(1, epochs + 1):
        order = rng.permutation(len(train_set))
        flips = rng.random((len(train_set), 2)) < 0.5
        total, seen = 0.0, 0
        batches = range(0, len(order), batch)
        for i in with_progress(batches, desc=f"epoch {epoch}/{epochs}", unit="batches"):
            idx = order[i:i + batch]
            part = mirror([train_set[j] for j in idx], flips[idx, 0], flips[idx, 1])
            terms = loss_terms(net, batch_tensors(part, heat_shape))
            opt.zero_grad()
            terms["loss"].backward()
            opt.step()
            sched.step()
            total += float(terms["loss"].detach()) * len(idx)
            seen += len(idx)
        val = validate(net, val_set, heat_shape, batch)
        history.append({"epoch": epoch, "train_loss": round(total / max(seen, 1), 5), "val": val,
                        "wall_s": round(time.perf_counter() - t0, 1)})  # fmt: skip
        log(f"epoch {epoch}: train loss {history[-1]['train_loss']}, validation {val}")
    refiner, refiner_history = None, []
    if refiner_cfg:
        refiner, refiner_history = train_refiner(cfg, train_set, val_set, rng, log)
    wall = time.perf_counter() - t0
    final = history[-1]["val"] if history else {}
    if refiner_history:
        final = {**final, **refiner_history[-1]["val"]}
    out_dir.mkdir(parents=True, exist_ok=True)
    plot_curve(history, out_dir / "training_curve.png")
    atomic_write(out_dir / "history.json", json.dumps(
        {"network": history, "refiner": refiner_history} if refiner_history else history,
        indent=1))  # fmt: skip
    meta = {
        "arch": arch, "parameters": parameter_count(net), "config_hash": config_hash(cfg),
        "config": cfg, "code_version": code_version(), "torch": torch.__version__,
        "frames": len(train_set), "val_frames": len(val_set), "epochs": epochs,
        "train_split": train_split, "val_split": "tune", "wall_s": round(wall, 1),
        "render_s": round(t_render, 1), "threads": int(b["threads"]), "workers": workers,
        "final_validation": final, "present_threshold": 0.5,
    }  # fmt: skip
    if refiner is not None:
        meta["refiner"] = {k: refiner_cfg[k] for k in DEFAULT_REFINER if k in refiner_cfg}
        meta["refiner_parameters"] = parameter_count(refiner)
    write_weights(net, meta, Path(weights), Path(meta_path), refiner)
    try:  # the onnxruntime copy (localizer cnn_onnx), when the exporter is installed
        onnx_file: str | None = str(export_onnx(weights, meta=meta_path))
    except ImportError as exc:
        onnx_file = None
        log(f"no ONNX export ({exc})")
    return {
        "onnx": onnx_file,
        "wall_s": round(wall, 1), "render_s": round(t_render, 1), "frames": len(train_set),
        "val_frames": len(val_set), "epochs": epochs, "parameters": meta["parameters"],
        "weights_bytes": Path(weights).stat().st_size, "config_hash": meta["config_hash"],
        "final_val_tip_median_mm": final.get("tip_median_mm"),
        "final_val_detection_rate": final.get("detection_rate"),
        "final_val_false_positive_rate": final.get("false_positive_rate"),
        "final_val_angle_mae_deg": final.get("angle_mae_deg"),
        "final_val_loss": final.get("loss"),
        "final_val_refined_tip_median_mm": final.get("refined_tip_median_mm"),
        "first_train_loss": history[0]["train_loss"] if history else None,
        "final_train_loss": history[-1]["train_loss"] if history else None,
        "weights": str(weights), "metadata": str(meta_path), "out_dir": str(out_dir),
    }  # fmt: skip
