#!/usr/bin/env python
"""The needle localizer on image files, folders or a video: ``needle-gym localize``.

A thin wrapper that runs from a checkout; see :mod:`needle_gym.commands.localize`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("localize", sys.argv[1:]))
