"""Export the CNN localizer to ONNX, for onnxruntime: `needle-gym export-localizer`.

    needle-gym export-localizer [--weights needle_gym/localization/weights/cnn.pt] [--json]

Writes the network of ``--weights`` to ``.onnx`` beside them (``localizer="cnn_onnx"`` runs it),
with the weights' SHA-256 in the model's metadata, and checks that onnxruntime's outputs equal
torch's on a few inputs before it reports success. ``needle-gym train-localizer`` exports too,
when the ``onnx`` extra is installed; this command re-exports (new weights, another opset).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from needle_gym.commands.options import new_parser
from needle_gym.io import json_line
from needle_gym.localization.cnn import (
    WEIGHTS_FILE,
    CNNLocalizer,
    WeightsMissing,
    export_onnx,
)

TOLERANCE = 1e-4  # onnxruntime against torch, on standardised inputs (float32 sums)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command line of ``needle-gym export-localizer``."""
    p = new_parser(prog, __doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=WEIGHTS_FILE,
                   help="the weights to export (their metadata beside them, .json)")
    p.add_argument("--json", action="store_true", help="print one JSON object last")
    return p


def largest_difference(weights: Path, samples: int = 4) -> float:
    """The largest difference between the torch and onnxruntime outputs on random inputs."""
    torch_loc = CNNLocalizer(weights)
    onnx_loc = CNNLocalizer(weights, backend="onnx")
    w, h = torch_loc.size
    inputs = np.random.default_rng(0).integers(0, 256, (samples, h, w)).astype(np.uint8)
    pairs = zip(torch_loc.run(inputs), onnx_loc.run(inputs), strict=True)
    return max(float(np.max(np.abs(a - b))) for a, b in pairs)


def main(argv: list[str] | None = None, prog: str | None = None) -> int:
    """Run ``needle-gym export-localizer`` with ``argv``; returns the exit code."""
    p = build_parser(prog)
    args = p.parse_args(argv)
    try:
        out = export_onnx(args.weights)
    except (WeightsMissing, ImportError) as exc:
        p.error(str(exc))
    diff = largest_difference(args.weights)
    ok = diff <= TOLERANCE
    print(f"wrote {out} ({out.stat().st_size} bytes); onnxruntime against torch: largest "
          f"difference {diff:.2e} ({'ok' if ok else f'above {TOLERANCE:g}'})")  # fmt: skip
    if args.json:
        print(json_line({"onnx": str(out), "bytes": out.stat().st_size,
                         "max_abs_difference": diff, "ok": ok}))  # fmt: skip
    return 0 if ok else 1
