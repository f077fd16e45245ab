"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ray_session():
    """One local Ray cluster for the whole test session (Ray is an optional extra that
    ``make venv`` installs, so that CI exercises the backend)."""
    import ray

    from needle_gym.benchmark.backends import init_ray

    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()
