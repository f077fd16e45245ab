"""The README is the front door: its tables follow the code and its examples run."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from needle_gym.cli import COMMANDS
from needle_gym.envs.info import INFO_NAMES
from needle_gym.envs.observation import OBS_NAMES

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def table_column(header: str, column: int) -> list[str]:
    """The cells of one column of the Markdown table whose header line is ``header``."""
    lines = README[README.index(header):].splitlines()[2:]
    rows = [line for line in lines[: next(i for i, s in enumerate(lines) if not s.startswith("|"))]]
    return [row.split("|")[column + 1].strip().strip("`") for row in rows]


def test_readme_observation_table_is_the_observation_module_s():
    assert table_column("| index | name | unit | source | meaning |", 1) == list(OBS_NAMES)


def test_readme_info_table_is_the_info_module_s():
    assert table_column("| key | unit | meaning |", 0) == list(INFO_NAMES)


def test_readme_lists_every_command():
    assert table_column("| command | script | what it does |", 0) == list(COMMANDS)


@pytest.mark.slow
def test_readme_python_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README, re.S)
    assert blocks
    for code in blocks:
        subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True, timeout=300,
                       capture_output=True)  # fmt: skip


def test_readme_lists_every_scenario_with_its_summary():
    from needle_gym.envs.scenarios import get_scenario, scenario_names

    header = "| scenario | what makes it hard (the mechanism) |"
    assert table_column(header, 0) == list(scenario_names())
    assert table_column(header, 1) == [get_scenario(n).summary for n in scenario_names()]
