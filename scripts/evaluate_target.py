#!/usr/bin/env python
"""Target detector accuracy per medium on seeded rendered frames: ``needle-gym evaluate-target``.

A thin wrapper that runs from a checkout; see :mod:`needle_gym.commands.evaluate_target`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("evaluate-target", sys.argv[1:]))
