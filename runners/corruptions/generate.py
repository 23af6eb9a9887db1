"""Generate a corrupted copy of a sequence: streamed, parallel over frames, resumable, with a manifest."""
from __future__ import annotations

import os
import time
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file
from runners.corruptions.fast_paths import FAST_PATHS_VERSION, warm_up
from runners.corruptions.image_space import Backend, OutputChannels, corrupt_compact, expand_channels
from runners.corruptions.imagecorruptions_compat import library_versions
from runners.corruptions.registry import Branch, SeedPolicy, TemporalMode, branch_of, frame_seed
from runners.sequence_io import (
    Sequence, SequenceError, check_image_complete, load_sequence, output_frame_path, write_sequence_metadata,
)

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1


class FrameEncoding(str, Enum):
    """How output PNG frames are compressed (lossless either way: the pixels are the same)."""

    AUTO = "auto"        # STORED for frames that barely compress (noise), DEFLATE otherwise (see _is_incompressible)
    DEFLATE = "deflate"  # OpenCV's default PNG encoding (zlib level 1, sub filter)
    STORED = "stored"    # zlib level 0, no filter: ~10x faster to encode and decode, ~2x larger for smooth frames


STORED_RATIO = 0.85  # AUTO stores a frame uncompressed when sampled rows compress to more than this fraction


class GenerationError(RuntimeError):
    """An output folder cannot be (re)used: it holds a different variant, or generation failed."""


@dataclass(frozen=True)
class GenerationResult:
    """What :func:`generate_variant` did."""

    out_dir: Path
    status: str            # "generated" (fresh), "completed" (resumed an interrupted run), "reused"
    frames_written: int
    frames_total: int
    elapsed_s: float
    manifest_path: Path


@dataclass(frozen=True)
class _Job:
    """Everything a worker needs to produce one frame (picklable)."""

    sequence: Sequence
    out_dir: Path
    branch: Branch
    family: str
    severity: int
    sequence_id: str
    temporal: TemporalMode
    repeat: int
    backend: Backend
    output: OutputChannels
    depth_provider: Any
    compact_gray_png: bool = True
    frame_encoding: FrameEncoding = FrameEncoding.AUTO


def _frame_seed(job: _Job, index: int) -> int:
    return frame_seed(job.sequence_id, job.family, job.severity, index, job.repeat,
                      coherent=job.temporal is TemporalMode.FIXED)


def _depth_for(job: _Job, index: int) -> np.ndarray | None:
    if job.depth_provider is None:
        return None
    return job.depth_provider.depth(job.sequence, index)


def _needs_depth(job: _Job) -> bool:
    if job.branch is Branch.GEOMETRY_AWARE:
        from runners.corruptions.geometry_params import GeometryFamily

        return bool(GeometryFamily(job.family).needs_depth)
    if job.branch is Branch.COMPOUND:
        from runners.corruptions.compound import parse_compound

        needs = parse_compound(job.family).needs_depth
        return bool(needs() if callable(needs) else needs)
    return False


def corrupt_frame(job: _Job, index: int, temporal_state: dict | None = None) -> np.ndarray:
    """The corrupted frame ``index`` of ``job`` (reads input, depth if needed, dispatches by branch)."""
    image = _corrupt_frame_compact(job, index, temporal_state)
    return image if job.output is OutputChannels.GRAY else expand_channels(image)


def _corrupt_frame_compact(job: _Job, index: int, temporal_state: dict | None = None) -> np.ndarray:
    """As :func:`corrupt_frame`, but HxW where the three channels are equal (and for gray output)."""
    seed = _frame_seed(job, index)
    if job.branch is Branch.CLEAN:
        image = job.sequence.read_frame(index, "gray" if job.sequence.is_gray else "rgb")
    elif job.branch is Branch.IMAGE_SPACE:
        # A gray frame stands for three identical channels (the paper's channel policy).
        mode = "gray" if job.sequence.is_gray else "rgb"
        image = corrupt_compact(job.sequence.read_frame(index, mode), job.family, job.severity, seed,
                                backend=job.backend)
    else:
        rgb = job.sequence.read_frame(index, "rgb")
        depth = _depth_for(job, index) if _needs_depth(job) else None
        if job.branch is Branch.GEOMETRY_AWARE:
            from runners.corruptions.geometry_aware import apply_geometry

            image = apply_geometry(job.family, rgb, job.severity, depth, seed, frame_index=index,
                                   temporal_state=temporal_state, intrinsics=job.sequence.intrinsics)
        else:
            from runners.corruptions.compound import apply_compound

            image = apply_compound(job.family, rgb, job.severity, depth, seed, frame_index=index,
                                   temporal_state=temporal_state, intrinsics=job.sequence.intrinsics)
    if job.output is OutputChannels.GRAY and image.ndim == 3:
        import cv2

        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


_WORKER_JOB: _Job | None = None


def _init_worker(job: _Job) -> None:
    global _WORKER_JOB
    _WORKER_JOB = job
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _write_one(job: _Job, index: int, temporal_state: dict | None = None) -> tuple[int, str]:
    path = output_frame_path(job.sequence, job.out_dir, index)
    try:
        image = _corrupt_frame_compact(job, index, temporal_state)
    except Exception as error:  # keep the type, say which frame failed
        error.add_note(f"while corrupting frame {index} ({job.sequence.frame_paths[index]}) with "
                       f"{job.branch.value}/{job.family} s{job.severity}")
        raise
    if job.compact_gray_png and image.ndim == 3 and _channels_equal(image):
        image = image[..., 0]  # lossless: decoding a 1-channel PNG as colour gives the same three channels
    elif not job.compact_gray_png and image.ndim == 2 and job.output is not OutputChannels.GRAY:
        image = expand_channels(image)
    data = _png_bytes(image, path, job.frame_encoding)
    # No fsync per frame: the rename stays atomic, and a resume re-checks frames against the manifest.
    atomic_write_bytes(path, data, durable=False)
    return index, sha256_bytes(data)


def _is_incompressible(image: np.ndarray) -> bool:
    """True when ~8 sampled rows deflate to more than STORED_RATIO of their size (noise-like frames)."""
    rows = np.ascontiguousarray(image[:: max(1, image.shape[0] // 8)]).tobytes()
    return len(zlib.compress(rows, 1)) > STORED_RATIO * len(rows)


def _png_bytes(image: np.ndarray, path: Path, encoding: FrameEncoding) -> bytes:
    """PNG bytes of a uint8 gray (HxW) or RGB (HxWx3) frame under ``encoding``."""
    import cv2

    if image.dtype != np.uint8 or image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3):
        raise SequenceError(f"{path}: refusing to write a {image.dtype} image of shape {image.shape}")
    stored = encoding is FrameEncoding.STORED or (encoding is FrameEncoding.AUTO and _is_incompressible(image))
    params = [cv2.IMWRITE_PNG_COMPRESSION, 0, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE] if stored else []
    ok, buffer = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image, params)
    if not ok:
        raise SequenceError(f"{path}: OpenCV could not encode the image")
    return buffer.tobytes()


def _channels_equal(image: np.ndarray) -> bool:
    first = image[0]
    if not (np.array_equal(first[:, 0], first[:, 1]) and np.array_equal(first[:, 0], first[:, 2])):
        return False  # cheap early exit for colour frames
    return bool(np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 0], image[..., 2]))


def _worker(index: int) -> tuple[int, str]:
    assert _WORKER_JOB is not None
    return _write_one(_WORKER_JOB, index)


def _input_record(sequence: Sequence) -> dict[str, Any]:
    frames = [sha256_file(p) for p in sequence.frame_paths]
    return {"root": str(sequence.root), "name": sequence.name, "layout": sequence.layout, "frames": len(sequence),
            "frame_sha256": frames, "digest": sha256_bytes("".join(frames).encode())}


def _parameters(job: _Job, seed_policy: SeedPolicy) -> dict[str, Any]:
    provider = job.depth_provider
    depth_source = None
    if provider is not None and _needs_depth(job):
        params = provider.parameters() if hasattr(provider, "parameters") else {}
        depth_source = {"provider": getattr(provider, "name", type(provider).__name__), "parameters": params}
    return {"branch": job.branch.value, "family": job.family, "severity": job.severity,
            "sequence_id": job.sequence_id, "seed_policy": seed_policy.value, "temporal": job.temporal.value,
            "repeat": job.repeat, "backend": job.backend.value, "output_channels": job.output.value,
            "compact_gray_png": job.compact_gray_png, "depth_source": depth_source,
            **({"fast_paths_version": FAST_PATHS_VERSION}
               if job.branch is Branch.IMAGE_SPACE and job.backend is Backend.FAST else {})}


def _read_manifest(path: Path) -> dict[str, Any] | None:
    import json

    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise GenerationError(f"{path}: unreadable manifest ({error}); remove the folder to regenerate") from error


def _complete_and_valid(manifest: dict[str, Any], sequence: Sequence, out_dir: Path) -> bool:
    if not manifest.get("complete"):
        return False
    hashes = manifest.get("output_sha256", [])
    if len(hashes) != len(sequence):
        return False
    return all(output_frame_path(sequence, out_dir, i).is_file() and
               sha256_file(output_frame_path(sequence, out_dir, i)) == h for i, h in enumerate(hashes))


def _existing_good_frame(path: Path) -> str | None:
    """sha256 of an already written frame if it is a complete PNG (atomic writes make partial ones rare)."""
    if not path.is_file():
        return None
    data = path.read_bytes()
    try:
        check_image_complete(path, data)
    except SequenceError:
        return None
    return sha256_bytes(data)


def generate_variant(sequence: Sequence | str | Path, family: str, severity: int, out_dir: str | Path, *,
                     branch: Branch | str | None = None, seed_policy: SeedPolicy | str = SeedPolicy.SHA256,
                     temporal: TemporalMode | str = TemporalMode.PER_FRAME, workers: int = 1,
                     backend: Backend | str = Backend.FAST, output_channels: OutputChannels | str = OutputChannels.RGB,
                     depth_provider: Any = None, repeat: int = 0, sequence_id: str | None = None,
                     compact_gray_png: bool = True, frame_encoding: FrameEncoding | str = FrameEncoding.AUTO,
                     progress: bool = True) -> GenerationResult:
    """Write ``sequence`` corrupted by ``family`` at ``severity`` into ``out_dir`` (same layout) + manifest.json.

    A complete output with matching parameters and hashes is reused; an interrupted one is completed (only
    missing frames are computed); an output of different parameters is refused. Frames are written
    atomically, one at a time, by ``workers`` processes. Geometry-aware/compound runs with a temporal mode
    other than per-frame carry a state across frames, so they run in order in one process.
    ``compact_gray_png``: a frame whose three channels are equal is stored as a 1-channel PNG (same pixels
    when read as colour, ~3x cheaper to encode); False stores every frame as a 3-channel PNG.
    ``frame_encoding``: PNG compression (pixels identical either way, so not part of the variant's identity;
    recorded in the manifest).
    """
    from tqdm.auto import tqdm

    started = time.perf_counter()
    seq = sequence if isinstance(sequence, Sequence) else load_sequence(sequence)
    family = getattr(family, "value", family)
    resolved_branch = branch_of(family, branch)
    temporal_mode, policy = TemporalMode(temporal), SeedPolicy(seed_policy)
    if resolved_branch is not Branch.CLEAN and severity not in (1, 2, 3, 4, 5):
        raise ValueError(f"severity must be 1..5, got {severity!r}")
    if depth_provider is None and seq.depth_paths is not None and resolved_branch in (Branch.GEOMETRY_AWARE,
                                                                                      Branch.COMPOUND):
        from runners.corruptions.depth import DatasetDepth

        depth_provider = DatasetDepth()
    out = Path(out_dir).expanduser().resolve()
    job = _Job(seq, out, resolved_branch, family, int(severity), sequence_id or seq.name, temporal_mode,
               int(repeat), Backend(backend), OutputChannels(output_channels), depth_provider, compact_gray_png,
               FrameEncoding(frame_encoding))
    parameters = _parameters(job, policy)
    manifest_path = out / MANIFEST_NAME
    existing = _read_manifest(manifest_path)
    if existing is not None and existing.get("parameters") != parameters:
        raise GenerationError(f"{manifest_path}: holds a different variant ({existing.get('parameters')}); "
                              f"refusing to mix it with {parameters}")
    inputs = _input_record(seq)
    if existing is not None and existing.get("input", {}).get("digest") != inputs["digest"]:
        raise GenerationError(f"{manifest_path}: made from different input frames than {seq.root}")
    if existing is not None and _complete_and_valid(existing, seq, out):
        return GenerationResult(out, "reused", 0, len(seq), time.perf_counter() - started, manifest_path)

    manifest = {"manifest_version": MANIFEST_VERSION, "complete": False, "parameters": parameters,
                "input": inputs, "library_versions": library_versions(),
                "frame_encoding": job.frame_encoding.value,
                "frames": len(seq), "output_layout": seq.layout,
                "output_frames": [output_frame_path(seq, out, i).relative_to(out).as_posix() for i in range(len(seq))],
                "seeds": [_frame_seed(job, i) for i in range(len(seq))]}
    atomic_write_json(manifest_path, manifest)  # marked incomplete until every frame is written
    for stale in out.rglob(".*.tmp"):  # temporary files of writes interrupted by a kill
        stale.unlink(missing_ok=True)

    sequential_state = temporal_mode is not TemporalMode.PER_FRAME and resolved_branch in (Branch.GEOMETRY_AWARE,
                                                                                         Branch.COMPOUND)
    hashes: list[str | None] = [None] * len(seq)
    # Frames are trusted only under a manifest of the same variant (written before any frame); stateful
    # temporal runs cannot resume mid-sequence, their state is rebuilt from frame 0.
    if existing is not None and not sequential_state:
        recorded = existing.get("output_sha256") or [None] * len(seq)
        for i in range(len(seq)):
            digest = _existing_good_frame(output_frame_path(seq, out, i))
            hashes[i] = digest if recorded[i] in (None, digest) else None  # a recorded hash must match
    todo = [i for i, h in enumerate(hashes) if h is None]
    resumed = existing is not None
    bar = tqdm(total=len(todo), desc=f"{family} s{severity}", unit="frame", disable=not progress, leave=False)
    try:
        if sequential_state:
            state: dict = {}
            for i in todo:
                hashes[i] = _write_one(job, i, state)[1]
                bar.update()
        elif workers <= 1 or len(todo) <= 1:
            for i in todo:
                hashes[i] = _write_one(job, i)[1]
                bar.update()
        else:
            if resolved_branch is Branch.IMAGE_SPACE and job.backend is Backend.FAST:
                # Fill tables/caches once here; the forked workers inherit them instead of each rebuilding.
                warm_up(family, job.severity, (seq.intrinsics.height, seq.intrinsics.width))
            with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(job,)) as pool:
                for index, digest in pool.map(_worker, todo, chunksize=max(1, len(todo) // (8 * workers))):
                    hashes[index] = digest
                    bar.update()
    finally:
        bar.close()
    write_sequence_metadata(seq, out, copy_depth=True)
    manifest.update(complete=True, output_sha256=hashes, elapsed_s=round(time.perf_counter() - started, 3))
    atomic_write_json(manifest_path, manifest)
    status = "completed" if resumed else "generated"
    return GenerationResult(out, status, len(todo), len(seq), time.perf_counter() - started, manifest_path)


def variant_dir(root: str | Path, sequence_id: str, branch: Branch | str, family: str, severity: int,
                temporal: TemporalMode | str = TemporalMode.PER_FRAME, repeat: int = 0) -> Path:
    """Self-describing output folder: ``<root>/seq=<id>/branch=<b>/corruption=<f>/severity=<s>/...``."""
    return (Path(root) / f"seq={sequence_id}" / f"branch={Branch(branch).value}" / f"corruption={family}"
            / f"severity={int(severity)}" / f"temporal={TemporalMode(temporal).value}" / f"repeat={int(repeat)}")


def corrupt_single_frame(sequence: Sequence, family: str, severity: int, frame_index: int, *,
                         branch: Branch | str | None = None, temporal: TemporalMode | str = TemporalMode.PER_FRAME,
                         backend: Backend | str = Backend.FAST, depth_provider: Any = None, repeat: int = 0,
                         sequence_id: str | None = None) -> np.ndarray:
    """Exactly the frame :func:`generate_variant` would write for ``frame_index`` (same seed; RGB uint8).

    Stateful temporal modes of geometry-aware/compound families depend on earlier frames, so only the
    per-frame (and image-space fixed) modes are available for a single frame.
    """
    family = getattr(family, "value", family)
    resolved = branch_of(family, branch)
    mode = TemporalMode(temporal)
    if mode is not TemporalMode.PER_FRAME and resolved in (Branch.GEOMETRY_AWARE, Branch.COMPOUND):
        raise ValueError(f"{resolved.value}/{family}: temporal mode {mode.value!r} needs the preceding frames; "
                         f"use generate_variant")
    if depth_provider is None and sequence.depth_paths is not None and resolved in (Branch.GEOMETRY_AWARE,
                                                                                    Branch.COMPOUND):
        from runners.corruptions.depth import DatasetDepth

        depth_provider = DatasetDepth()
    job = _Job(sequence, Path("."), resolved, family, int(severity), sequence_id or sequence.name, mode,
               int(repeat), Backend(backend), OutputChannels.RGB, depth_provider)
    return corrupt_frame(job, frame_index)
