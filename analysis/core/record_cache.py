"""The content-addressed record cache shared by the standard evaluation and the audit's re-evaluation.

One JSON record per run, named ``<run id>--<key prefix>.json``; the key is the sha256 of everything the
record depends on (input hashes, evaluation convention, code version). A record is reused only when its
stored key and schema match, so a half-written or stale file is recomputed, never trusted.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Mapping

from runners.atomic_io import atomic_write_json, sha256_bytes

ASSOCIATION_MEMO_DIR = "by_association"  # beside a cache's records: results keyed by the poses an association paired
_UNSAFE = re.compile(r"[^A-Za-z0-9_.+-]+")


def content_key(parts: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of ``parts``."""
    return sha256_bytes(json.dumps(dict(parts), sort_keys=True, default=str).encode())


def record_file(root: str | Path, run_id: str, key: str) -> Path:
    """Where the record of ``run_id`` under ``key`` lives."""
    return Path(root) / f"{_UNSAFE.sub('__', run_id)}--{key[:20]}.json"


def read_record(path: Path, key: str, schema: str) -> dict | None:
    """The cached record when its key and schema match, else None (absent, half-written or stale)."""
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return record if isinstance(record, dict) and record.get("key") == key and record.get("schema") == schema else None


def write_record(path: Path, record: Mapping[str, Any]) -> Path:
    """Write one record atomically (complete or absent)."""
    return atomic_write_json(path, dict(record))
