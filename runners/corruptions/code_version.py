"""One hash of the code that makes a corrupted frame, for content-addressed caches of recomputed frames."""
from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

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
    digest = hashlib.sha256(json.dumps(library_versions(), sort_keys=True, default=str).encode())
    shared = [package / name for name in FRAME_MODULES if (package / name).is_file()]
    for source in sorted(Path(__file__).resolve().parent.glob("*.py")) + shared:
        digest.update(source.name.encode() + source.read_bytes())
    return digest.hexdigest()
