"""The package as a user installs it: a wheel, not a checkout, run from another folder."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from needle_gym.cli import COMMANDS
from needle_gym.envs.observation import OBS_NAMES

ROOT = Path(__file__).resolve().parent.parent


def test_the_listed_packages_are_the_folders_of_the_tree():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])  # fmt: skip
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for top in ("needle_gym", "agents")
        for p in (ROOT / top).rglob("__init__.py")
    }
    # the configs and the shipped policies ship from the top level; agents/ installs under a
    # name of the project's own (other distributions own ``agents``)
    found = {"needle_gym_agents" if name == "agents" else name for name in found}
    assert listed == found | {"needle_gym.configs", "needle_gym.models"}


@pytest.mark.slow
def test_wheel_installs_and_runs_from_another_folder(tmp_path):
    wheels, site, elsewhere = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    # built from a copy: setuptools keeps a build/ folder in the source tree, whose stale files
    # (a policy deleted since) would ride along into the wheel
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "runs", "*.egg-info", "__pycache__", ".pytest_cache"))
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels),
                    str(src)], check=True, capture_output=True, timeout=300)  # fmt: skip
    (wheel,) = wheels.glob("needle_gym-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)],
                   check=True, capture_output=True, timeout=300)  # fmt: skip
    # the wheel's copy first; the dependencies from this interpreter's environment
    env = {**os.environ, "PYTHONPATH": str(site)}
    env.pop("NEEDLE_GYM_CONFIG_DIR", None)
    code = (
        "import gymnasium as gym, needle_gym, needle_gym.config as c\n"
        "obs, info = gym.make('NeedleInsert-v0').reset(seed=0)\n"
        "print(needle_gym.__file__); print(c.config_dir()); print(obs.shape)\n"
        "from needle_gym.envs.scenarios import scenario_names\n"
        "env = gym.make('NeedleInsert-v0', scenario='moving_target'); env.reset(seed=0)\n"
        "print(','.join(scenario_names()), env.unwrapped.episode.cfg.tissue_motion.moves)\n"
        "from needle_gym_agents.shipped import models_dir, shipped_names\n"
        "print(models_dir()); print(','.join(shipped_names()))\n"
        "import sys; from needle_gym.registry import make_agent\n"
        "print(sys.modules[type(make_agent('pd', 'velocity')).__module__].__file__)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], cwd=elsewhere, env=env, text=True,
                         capture_output=True, timeout=300, check=True)  # fmt: skip
    module_file, configs, shape, scenarios, models, shipped, pd = run.stdout.split("\n")[:7]
    # the agents by name, through the wheel's entry points, from the wheel's own copy
    assert Path(pd).is_relative_to(site) and Path(pd).parent.name == "needle_gym_agents"
    assert Path(models).is_relative_to(site)  # the shipped policies, inside the wheel
    # every policy of the source tree's models/, and nothing else
    assert shipped.split(",") == sorted(p.stem for p in (ROOT / "models").glob("*.zip"))
    assert scenarios.startswith("default,force,moving_target") and scenarios.endswith("True")
    assert Path(module_file).is_relative_to(site) and Path(configs).is_relative_to(site)
    assert shape == f"({len(OBS_NAMES)},)"
    script = site / "bin" / "needle-gym"  # the installed console entry point
    helped = subprocess.run([str(script), "--help"], cwd=elsewhere, env=env, text=True,
                            capture_output=True, timeout=120, check=True)  # fmt: skip
    for name in COMMANDS:
        assert name in helped.stdout
