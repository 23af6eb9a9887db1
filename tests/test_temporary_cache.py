"""Tests never write into the report's ``data/cache``: the session's cache is a temporary folder (conftest)."""
from __future__ import annotations

import os
import subprocess
import sys

from runners import config


def test_the_cache_is_the_session_folder_not_data_cache(temporary_cache):
    here = config.cache_dir()
    assert here == temporary_cache.resolve()
    assert here != config.CACHE_DIR.resolve() and config.CACHE_DIR.resolve() not in here.parents


def test_processes_started_by_tests_use_it_too(temporary_cache):
    code = "from runners.config import cache_dir; print(cache_dir())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ}).stdout.strip()
    assert out == str(temporary_cache.resolve())
