"""Atomic file writes and content hashing shared by every producer and consumer."""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from runners.errors import ProjectError

_CHUNK = 1 << 20


def _read_umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


# Read once at import (changing the umask is process-wide, so never do it while threads write).
_FILE_MODE = 0o666 & ~_read_umask()  # what a plain open() gives a new file; mkstemp alone gives 0600


def sha256_file(path: str | os.PathLike) -> str:
    """Return the hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def sha256_bytes(data: bytes) -> str:
    """Return the hex sha256 of a byte string."""
    return hashlib.sha256(data).hexdigest()


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = True) -> Path:
    """Write ``data`` to ``path`` via a temporary file in the same folder and an atomic rename.

    ``durable=False`` skips the fsync: readers still see the old or the whole new file (the rename is
    atomic), but after a power loss the file may be empty — fine for bulk outputs that a hash-checked
    manifest validates on resume, not for records.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            if durable:
                os.fsync(handle.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, target)
    except OSError as error:
        Path(tmp).unlink(missing_ok=True)
        named = with_path(error, target)
        if named is error:
            raise
        raise named from error
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


class WriteError(ProjectError, OSError):
    """A write failed (disk full, quota, read-only file system); the message names the file, errno is kept."""


def with_path(error: OSError, path: str | os.PathLike) -> OSError:
    """``error`` itself when it names a file; else the same errno as a ``WriteError`` naming ``path`` (a full
    disk surfaces from ``write``/``fsync``/``sendfile`` as a bare "[Errno 28] No space left on device")."""
    if error.filename is not None:
        return error
    return WriteError(error.errno, error.strerror or str(error), str(path))


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Atomically write UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Atomically write an object as indented, key-sorted JSON."""
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n")
