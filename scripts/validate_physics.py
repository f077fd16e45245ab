#!/usr/bin/env python
"""The tissue FEM and the needle model against analytic solutions: ``needle-gym validate-physics``.

A thin wrapper that runs from a checkout; see :mod:`needle_gym.commands.validate_physics`.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("validate-physics", sys.argv[1:]))
