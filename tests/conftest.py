"""Shared fixtures: the ``shared`` folder (skip with a reason when absent) and a temporary cache per session.

Matplotlib is set to its headless Agg backend before any test imports it. evo is used for association,
alignment, metrics and trajectory I/O only (never ``evo.tools.plot``), so it has no settings to set here.
"""
from __future__ import annotations

import os
import shutil

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from runners.config import ENV_VARS, shared_dir

SKIP_NO_SHARED = "needs ../shared (the project's shared data folder, always present in CI); set FOD_SHARED"
CACHE_ENV = ENV_VARS["cache"]


@pytest.fixture(scope="session", autouse=True)
def temporary_cache(tmp_path_factory):
    """Every cache a test writes (extracted archive, evaluation records, depth, vocabulary) lands here.

    Tests must not write into the report's ``data/cache``: ``runners.config.cache_dir`` reads ``$FOD_CACHE``
    at call time, so setting it before the first test sends every cache, and those of the processes the tests
    start (they inherit the environment), to one folder that is removed when the session ends. Tests that
    need a cache of their own still set ``FOD_CACHE`` or pass ``cache=`` themselves.
    """
    path = tmp_path_factory.mktemp("fod_cache")
    previous = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(path)
    try:
        yield path
    finally:
        if previous is None:
            os.environ.pop(CACHE_ENV, None)
        else:
            os.environ[CACHE_ENV] = previous
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(scope="session")
def shared():
    """Path of ``../shared``; skips the test with a clear reason when it is absent."""
    path = shared_dir()
    if path is None:
        pytest.skip(SKIP_NO_SHARED)
    return path


@pytest.fixture
def no_shared(tmp_path, monkeypatch):
    """A clone with no ../shared: every input location unset, a fresh cache, short fetch timeouts; returns the
    cache (the fetch tests' machine without the shared folder)."""
    from runners.fetch import TIMEOUT_ENV

    for key in ("archive", "kitti_poses", "sequences", "corruption_samples", "offline", "mirror"):
        monkeypatch.delenv(ENV_VARS[key], raising=False)
    (tmp_path / "empty-shared").mkdir()
    monkeypatch.setenv(ENV_VARS["shared"], str(tmp_path / "empty-shared"))
    monkeypatch.setenv(ENV_VARS["cache"], str(tmp_path / "cache"))
    monkeypatch.setenv(TIMEOUT_ENV, "10")
    return tmp_path / "cache"
