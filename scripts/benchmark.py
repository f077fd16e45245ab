#!/usr/bin/env python
"""Benchmark insertion agents in the five media, or the env's speed: ``needle-gym benchmark``.

    python scripts/benchmark.py [--agent pd] [--episodes 8] [--media gelatin agar ...] [--json]
    python scripts/benchmark.py --speed [--json]

A thin wrapper over :mod:`needle_gym.commands.benchmark` (``--help`` for the options).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout

from needle_gym.cli import run_command  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_command("benchmark", sys.argv[1:]))
