"""One hash of the code that makes a corrupted frame (``runners.code_version.source_code_version`` over it), for content-addressed caches of recomputed frames."""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

from runners.code_version import source_code_version

# modules outside runners/corruptions whose code shapes a corrupted frame (reading, intrinsics, depth maps)
FRAME_MODULES = ("sequence_io.py", "camera.py", "tum_camera.py")


@lru_cache(maxsize=1)
def corruption_code_version() -> str:
    """sha256 of ``runners/corruptions/*.py``, the sequence reader/writer and camera models, and the corruption
    libraries' versions.

    Part of the key of every cached recomputation (the generation page's read-back verdicts, the sample pages'
    frames), so any change to a corruption's code recomputes them instead of trusting an old result."""
    from runners.corruptions.imagecorruptions_compat import library_versions

    package = Path(__file__).resolve().parent.parent  # runners/
    modules = [f"corruptions/{source.name}" for source in sorted((package / "corruptions").glob("*.py"))]
    modules += [name for name in FRAME_MODULES if (package / name).is_file()]
    return source_code_version(package, modules, json.dumps(library_versions(), sort_keys=True, default=str))
