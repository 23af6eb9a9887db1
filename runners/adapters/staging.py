"""Input staging shared by adapters: frame links, frame lists, calibration text, input hashes."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from runners.atomic_io import atomic_write_text, sha256_file
from runners.preflight import PreflightError, frame_manifest_sha256
from runners.sequence_io import Intrinsics, Sequence


def load_checked_sequence(sequence_dir: str | Path) -> Sequence:
    """Load a sequence and check its structure and camera (``runners.preflight.open_sequence`` without decoding
    the frames); a ``PreflightError`` (a ``SetupError``) otherwise."""
    from runners.preflight import open_sequence

    return open_sequence(sequence_dir, decode=False)


def variant_label(root: Path) -> dict[str, Any] | None:
    """(branch, family, severity) that a generated variant's ``manifest.json`` records, or None without one."""
    manifest = Path(root) / "manifest.json"
    if not manifest.is_file():
        return None
    try:
        parameters = json.loads(manifest.read_text(encoding="utf-8")).get("parameters") or {}
    except (OSError, ValueError, AttributeError) as error:
        raise PreflightError(f"bad input sequence: {manifest}: unreadable manifest ({error})") from error
    return {name: parameters.get(name) for name in ("branch", "family", "severity")}


def check_variant_label(root: Path, key) -> None:
    """A run's variant label (corruption, severity, branch of its key) is what the folder's manifest says it
    holds; a mislabelled variant is bad input (``PreflightError``), never recorded under the wrong label."""
    label = variant_label(root)
    if label is None or label.get("family") is None:
        return
    same = label["family"] == key.corruption and label.get("severity") == key.severity and (
        not key.branch or not label.get("branch") or label["branch"] == key.branch)
    if not same:
        raise PreflightError(
            f"bad input sequence: {Path(root) / 'manifest.json'}: holds {label.get('branch')}/{label['family']} "
            f"severity {label.get('severity')}, but the run is labelled corruption={key.corruption} "
            f"severity={key.severity}{f' branch={key.branch}' if key.branch else ''}; accepted: the label its "
            "manifest records")


def link_frames(sequence: Sequence, folder: Path, stem_width: int = 6) -> list[str]:
    """Symlink the frames into ``folder`` as ``000000.png, 000001.png, ...`` (sorted = frame order).

    Returns the link names. Trackers that list a folder (DPVO, DROID-SLAM) then see exactly the sequence's
    frames in order, and an index maps back to the sequence's own timestamp.
    """
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for index, source in enumerate(sequence.frame_paths):
        name = f"{index:0{stem_width}d}{source.suffix.lower()}"
        target = folder / name
        try:
            os.symlink(Path(source).resolve(), target)
        except OSError:
            shutil.copyfile(source, target)
        names.append(name)
    return names


def format_time(t: float) -> str:
    """A timestamp as text that reads back to the same float64."""
    return repr(float(t))


def write_frame_list(path: Path, times: Iterable[float], names: Iterable[str], header: Iterable[str] = ()) -> Path:
    """``timestamp name`` lines (TUM ``rgb.txt`` style), optional header lines first."""
    lines = list(header) + [f"{format_time(t)} {name}" for t, name in zip(times, names)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def write_pinhole_calib_txt(intrinsics: Intrinsics, path: Path) -> Path:
    """DPVO / DROID-SLAM ``calib.txt``: ``fx fy cx cy [k1 k2 p1 p2 [k3]]`` on one line, space-separated."""
    values = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, *intrinsics.distortion]
    return atomic_write_text(path, " ".join(repr(float(v)) for v in values) + "\n")


def frame_rate(sequence: Sequence) -> float:
    """Frames per second from the median frame interval."""
    stamps = np.asarray(sequence.timestamps, dtype=np.float64)
    if stamps.size < 2:
        return 10.0
    return float(1.0 / np.median(np.diff(stamps)))


def input_digest(sequence: Sequence, hash_frame_content: bool = False) -> dict[str, Any]:
    """Hashes that identify a run's input: frame list (names, sizes, times), metadata files, optional content.

    Content hashing reads every frame (slow for long sequences): the sweep computes this once per sequence.
    """
    content = hashlib.sha256()
    for path in sequence.frame_paths if hash_frame_content else ():
        content.update(sha256_file(path).encode())
    intr = sequence.intrinsics
    return {
        "sequence_dir": str(sequence.root),
        "sequence_name": sequence.name,
        "layout": str(getattr(sequence.layout, "value", sequence.layout)),
        "n_frames": len(sequence),
        "t_first": float(sequence.timestamps[0]),
        "t_last": float(sequence.timestamps[-1]),
        "intrinsics": {"fx": intr.fx, "fy": intr.fy, "cx": intr.cx, "cy": intr.cy, "width": intr.width,
                       "height": intr.height, "distortion": list(intr.distortion)},
        "camera_source": sequence.camera_source,
        "frame_manifest_sha256": frame_manifest_sha256(sequence),
        "frame_content_sha256": content.hexdigest() if hash_frame_content else None,
        "metadata_sha256": {path.relative_to(sequence.root).as_posix(): sha256_file(path)
                            for path in sorted(sequence.metadata_files) if path.is_file()},
        "variant_sha256": _variant_identity(sequence.root),
    }


def _variant_identity(root: Path) -> str | None:
    """For a corrupted variant: sha256 of its manifest's parameters and output frame hashes (else None)."""
    manifest = Path(root) / "manifest.json"
    if not manifest.is_file():
        return None
    try:
        content = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    identity = {"parameters": content.get("parameters"), "output_sha256": content.get("output_sha256")}
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()
