#!/usr/bin/env python
"""Train the CNN needle localizer: ``needle-gym train-localizer``.

A thin wrapper over :mod:`needle_gym.commands.train_localizer` (``--help`` for the options).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("train-localizer", sys.argv[1:]))
