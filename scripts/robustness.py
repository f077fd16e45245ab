#!/usr/bin/env python
"""Robustness sweeps, breaking points per axis and localizer: ``needle-gym robustness``.

    python scripts/robustness.py --preset quick [--json]
    python scripts/robustness.py --axes latency --localizers oracle,fast --trackers raw,gated

A thin wrapper over :mod:`needle_gym.commands.robustness` (``--help`` for the options).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("robustness", sys.argv[1:]))
