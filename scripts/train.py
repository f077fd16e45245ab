#!/usr/bin/env python
"""Train a stable-baselines3 policy and evaluate it: ``needle-gym train``.

A thin wrapper over :mod:`needle_gym.commands.train` (``--help`` for the options).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("train", sys.argv[1:]))
