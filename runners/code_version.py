"""The code version, defined once: the project's git commit, and a digest of the source that computes a record.

Run records, the report's provenance and the evaluation caches all say which code made them; each uses one of
the two functions here (``runners.run_record``, ``analysis.core.provenance``, ``analysis.core.evaluate``,
``analysis.archive.reevaluation``), so what counts as "the same code" cannot drift between them.
"""
from __future__ import annotations

import hashlib
import subprocess
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterable

from runners.config import PROJECT_ROOT


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@lru_cache(maxsize=1)
def git_code_version() -> dict[str, Any]:
    """Git commit and dirty flag (tracked files only) of this project's checkout; both None outside one."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return {"commit": commit, "dirty": bool(status) if status is not None else None}


def source_code_version(folder: str | Path, modules: Iterable[str], extra: str = "") -> str:
    """sha256 of ``extra`` (e.g. a library version) then of each module file's bytes under ``folder``, in order.

    A change to any listed module (or to ``extra``) changes the digest, which invalidates cached records keyed on it.
    """
    digest = hashlib.sha256(extra.encode())
    for name in modules:
        digest.update((Path(folder) / name).read_bytes())
    return digest.hexdigest()
