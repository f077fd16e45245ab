#!/usr/bin/env python
"""The paper's Kalman tracking study (Q/R tuning): ``needle-gym tracking-study``.

    python scripts/tracking_study.py [--protocol paper|grid] [--sensing oracle|image] [--json]

A thin wrapper over :mod:`needle_gym.commands.tracking_study` (``--help`` for the options).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("tracking-study", sys.argv[1:]))
