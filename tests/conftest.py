"""Shared fixtures: the ``shared`` folder (skip with a reason when absent) and evo's settings."""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from runners.config import shared_dir

SKIP_NO_SHARED = "needs ../shared (the project's shared data folder, always present in CI); set FOD_SHARED"


@pytest.fixture(scope="session")
def shared():
    """Path of ``../shared``; skips the test with a clear reason when it is absent."""
    path = shared_dir()
    if path is None:
        pytest.skip(SKIP_NO_SHARED)
    return path
