#!/usr/bin/env python
"""The B-mode renderer against its physics, and a gallery: ``needle-gym validate-ultrasound``.

A thin wrapper that runs from a checkout; see :mod:`needle_gym.commands.validate_ultrasound`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("validate-ultrasound", sys.argv[1:]))
