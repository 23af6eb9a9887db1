"""Generate a corrupted copy of a sequence: streamed, parallel over frames, resumable, with a manifest."""
from __future__ import annotations

import os
import time
import zlib
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Callable

import numpy as np

from runners.atomic_io import atomic_write_bytes, atomic_write_json, sha256_bytes, sha256_file
from runners.corruptions.fast_paths import fast_paths_version, warm_up
from runners.corruptions.image_space import Backend, OutputChannels, compact_channels, corrupt_compact, expand_channels
from runners.corruptions.imagecorruptions_compat import library_versions
from runners.corruptions.implementations import needs_depth, resolve
from runners.corruptions.registry import SeedPolicy, frame_seed
from runners.errors import ProjectError
from runners.sequence_io import (
    Sequence,
    SequenceError,
    check_image_complete,
    encode_png,
    load_sequence,
    output_frame_path,
    write_sequence_metadata,
)
from runners.vocabulary import Branch, TemporalMode, branch_of, check_severity
from runners.worker_pool import inheriting_context, worker_pool

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1


class FrameEncoding(str, Enum):
    """How output PNG frames are compressed (lossless either way: the pixels are the same)."""

    AUTO = "auto"        # DEFLATE where it saves most of the bytes, STORED otherwise (see _deflate_pays)
    DEFLATE = "deflate"  # OpenCV's default PNG encoding (zlib level 1, sub filter)
    STORED = "stored"    # zlib level 0, no filter: ~10x faster to encode and decode, ~2x larger for smooth frames


# AUTO deflates a frame only when its sampled rows deflate to at most this fraction of their size. Deflate costs
# ~15 ns a raw byte (~5 ms a gray KITTI frame, ~20 ms a 3-channel one, 10-20x storing it, and more than most
# corruptions), so it is spent only where it saves at least two thirds of the disk; noise, frost, blur and
# brightness frames (0.4-0.97 of their size deflated) are stored. Pixels are the same either way.
DEFLATE_RATIO = 1 / 3
SAMPLED_ROWS = 12  # rows the estimate deflates (evenly spaced): ~3 % of a KITTI frame's encoding cost


class GenerationError(ProjectError, RuntimeError):
    """An output folder cannot be (re)used: it holds a different variant, or generation failed."""


class StaleVariantError(GenerationError):
    """The folder holds this variant made with other parameters (e.g. by older corruption code): a caller
    that owns the folder (the live study) deletes and regenerates it; others get the error."""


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
    family_parameters: Any = None  # physical parameters replacing the severity's (severity_scale), or None


def _evolving_image_space(job: _Job) -> bool:
    return job.temporal is TemporalMode.EVOLVING and job.branch is Branch.IMAGE_SPACE


def _frame_seed(job: _Job, index: int) -> int | list[int]:
    """The seed of frame ``index``; evolving image-space frames have none of their own: [key seed, next key seed]."""
    if _evolving_image_space(job):
        from runners.corruptions.temporal_evolving import key_seeds

        return list(key_seeds(job.sequence_id, job.family, job.severity, index, job.repeat))
    return frame_seed(job.sequence_id, job.family, job.severity, index, job.repeat,
                      coherent=job.temporal is TemporalMode.FIXED)


def _depth_for(job: _Job, index: int) -> np.ndarray | None:
    if job.depth_provider is None:
        return None
    return job.depth_provider.depth(job.sequence, index)


def _with_dataset_depth(provider: Any, sequence: Sequence, branch: Branch) -> Any:
    """``provider``, or the sequence's own depth maps for a depth-using branch when none is given."""
    if provider is None and sequence.depth_paths is not None and branch in (Branch.GEOMETRY_AWARE, Branch.COMPOUND):
        from runners.corruptions.depth import DatasetDepth

        return DatasetDepth()
    return provider


def _needs_depth(job: _Job) -> bool:
    return needs_depth(job.branch, job.family)


class _FrameInputs:
    """The inputs of one frame (image per colour mode, depth), read once and shared by every variant."""

    def __init__(self, sequence: Sequence, index: int):
        self.sequence, self.index = sequence, index
        self._images: dict[str, np.ndarray] = {}
        self._depth: dict[int, np.ndarray | None] = {}

    def image(self, mode: str) -> np.ndarray:
        if mode not in self._images:
            image = self.sequence.read_frame(self.index, mode)
            image.flags.writeable = False  # shared by several variants: a corruption must not change it
            self._images[mode] = image
        return self._images[mode]

    def depth(self, job: _Job) -> np.ndarray | None:
        key = id(job.depth_provider)
        if key not in self._depth:
            depth = _depth_for(job, self.index)
            if depth is not None:
                depth.flags.writeable = False
            self._depth[key] = depth
        return self._depth[key]


def corrupt_frame(job: _Job, index: int, temporal_state: dict | None = None) -> np.ndarray:
    """The corrupted frame ``index`` of ``job`` (reads input, depth if needed, dispatches by branch)."""
    image = _corrupt_frame_compact(job, index, temporal_state)
    return image if job.output is OutputChannels.GRAY else expand_channels(image)


def _input_frame(job: _Job, inputs: _FrameInputs) -> np.ndarray:
    """The input frame as the image-space branches read it: a gray frame stands for three identical channels
    (the paper's channel policy)."""
    return inputs.image("gray" if job.sequence.is_gray else "rgb")


def _clean_frame(job: _Job, index: int, seed: Any, inputs: _FrameInputs, temporal_state: dict | None) -> np.ndarray:
    return _input_frame(job, inputs)


def _image_space_frame(job: _Job, index: int, seed: Any, inputs: _FrameInputs,
                       temporal_state: dict | None) -> np.ndarray:
    if _evolving_image_space(job):  # no seed of its own: the frame blends two key draws
        from runners.corruptions.temporal_evolving import corrupt_evolving

        return corrupt_evolving(_input_frame(job, inputs), job.family, job.severity, sequence_id=job.sequence_id,
                                frame_index=index, repeat=job.repeat)
    return corrupt_compact(_input_frame(job, inputs), job.family, job.severity, seed, backend=job.backend)


def _geometry_aware_frame(job: _Job, index: int, seed: Any, inputs: _FrameInputs,
                          temporal_state: dict | None) -> np.ndarray:
    from runners.corruptions.geometry_aware import apply_geometry

    rgb = inputs.image("rgb")
    depth = inputs.depth(job) if _needs_depth(job) else None
    return apply_geometry(job.family, rgb, job.severity, depth, seed, frame_index=index,
                          temporal_state=temporal_state, intrinsics=job.sequence.intrinsics,
                          parameters=job.family_parameters)


def _compound_frame(job: _Job, index: int, seed: Any, inputs: _FrameInputs, temporal_state: dict | None) -> np.ndarray:
    from runners.corruptions.compound import apply_compound

    rgb = inputs.image("rgb")
    depth = inputs.depth(job) if _needs_depth(job) else None
    return apply_compound(job.family, rgb, job.severity, depth, seed, frame_index=index,
                          temporal_state=temporal_state, intrinsics=job.sequence.intrinsics,
                          backend=job.backend.value,
                          **({"parameters": job.family_parameters} if job.family_parameters else {}))


# Branch -> the function that makes one frame of it (the family is then chosen by the branch's own table:
# fast_paths / the library, geometry_aware.RENDERERS, compound stages; runners.corruptions.implementations).
BRANCH_FRAMES: dict[Branch, Callable[[_Job, int, Any, _FrameInputs, dict | None], np.ndarray]] = {
    Branch.CLEAN: _clean_frame,
    Branch.IMAGE_SPACE: _image_space_frame,
    Branch.GEOMETRY_AWARE: _geometry_aware_frame,
    Branch.COMPOUND: _compound_frame,
}


def _corrupt_frame_compact(job: _Job, index: int, temporal_state: dict | None = None,
                           inputs: _FrameInputs | None = None) -> np.ndarray:
    """As :func:`corrupt_frame`, but HxW where the three channels are equal (and for gray output).

    The input frame is taken from ``inputs`` (read there once for all variants of a frame) when given.
    """
    inputs = inputs if inputs is not None else _FrameInputs(job.sequence, index)
    image = BRANCH_FRAMES[job.branch](job, index, _frame_seed(job, index), inputs, temporal_state)
    if job.output is OutputChannels.GRAY and image.ndim == 3:
        import cv2

        image = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return image


_WORKER_JOBS: tuple[_Job, ...] = ()


def _init_worker(jobs: tuple[_Job, ...]) -> None:
    global _WORKER_JOBS
    _WORKER_JOBS = jobs
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _write_one(job: _Job, index: int, temporal_state: dict | None = None,
               inputs: _FrameInputs | None = None) -> tuple[int, str]:
    path = output_frame_path(job.sequence, job.out_dir, index)
    try:
        image = _corrupt_frame_compact(job, index, temporal_state, inputs)
    except Exception as error:  # keep the type, say which frame failed
        error.add_note(f"while corrupting frame {index} ({job.sequence.frame_paths[index]}) with "
                       f"{job.branch.value}/{job.family} s{job.severity}")
        raise
    if job.compact_gray_png:
        image = compact_channels(image)  # lossless: a 1-channel PNG decodes as colour to the same three channels
    elif not job.compact_gray_png and image.ndim == 2 and job.output is not OutputChannels.GRAY:
        image = expand_channels(image)
    data = _png_bytes(image, path, job.frame_encoding)
    # No fsync per frame: the rename stays atomic, and a resume re-checks frames against the manifest.
    atomic_write_bytes(path, data, durable=False)
    return index, sha256_bytes(data)


def _write_frame_for_jobs(jobs: tuple[_Job, ...], task: tuple[int, list[int]]
                          ) -> tuple[list[tuple[int, int, str]], Exception | None]:
    """Write frame ``index`` of every job numbered in ``task`` from one read of its inputs.

    Returns what was written and the error that stopped the rest (raised by the caller once the written
    frames are recorded, so a failing variant does not cost the others their finished frames).
    """
    index, numbers = task
    inputs = _FrameInputs(jobs[numbers[0]].sequence, index)
    written: list[tuple[int, int, str]] = []
    try:
        for number in numbers:
            written.append((number, index, _write_one(jobs[number], index, None, inputs)[1]))
    except Exception as error:  # noqa: BLE001 - handed back with the frames written before it
        return written, error
    return written, None


def _deflate_pays(image: np.ndarray) -> bool:
    """True when SAMPLED_ROWS evenly spaced rows, PNG-Sub filtered (as libpng would), deflate to at most
    DEFLATE_RATIO of their size. A pure function of the pixels, so a frame's bytes stay reproducible."""
    channels = 1 if image.ndim == 2 else image.shape[2]
    rows = image[:: max(1, image.shape[0] // SAMPLED_ROWS)].reshape(-1, image.shape[1] * channels)
    filtered = rows.copy()
    np.subtract(rows[:, channels:], rows[:, :-channels], out=filtered[:, channels:])  # uint8: modulo 256
    return len(zlib.compress(filtered.tobytes(), 1)) <= DEFLATE_RATIO * filtered.nbytes


def _png_bytes(image: np.ndarray, path: Path, encoding: FrameEncoding) -> bytes:
    """PNG bytes of a gray (HxW) or RGB (HxWx3) frame under ``encoding``."""
    stored = encoding is FrameEncoding.STORED or (encoding is FrameEncoding.AUTO and not _deflate_pays(image))
    return encode_png(image, path, stored=stored)


def _worker(task: tuple[int, list[int]]) -> tuple[list[tuple[int, int, str]], Exception | None]:
    return _write_frame_for_jobs(_WORKER_JOBS, task)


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
            **({"fast_paths_version": fast_paths_version(_image_space_families(job))}
               if job.branch in (Branch.IMAGE_SPACE, Branch.COMPOUND) and job.backend is Backend.FAST else {}),
            **(_evolving_parameters() if _evolving_image_space(job) else {}),
            **({"severity_scale": "scene_relative", "fog_beta_per_m": job.family_parameters.beta_per_m}
               if job.family_parameters is not None else {})}


def _image_space_families(job: _Job) -> list[str]:
    """The image-space families whose fast paths make this variant's frames (a compound's image-space stages)."""
    if job.branch is Branch.COMPOUND:
        from runners.corruptions.compound import parse_compound

        composition = parse_compound(job.family)
        return [stage.family for stage in (composition.first, composition.second) if not stage.geometry_aware]
    return [job.family]


def _evolving_parameters() -> dict[str, Any]:
    from runners.corruptions.temporal_evolving import EVOLVING_PERIOD, EVOLVING_VERSION

    return {"evolving_period": EVOLVING_PERIOD, "evolving_version": EVOLVING_VERSION}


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


@dataclass(frozen=True)
class VariantSpec:
    """One variant to generate: family, severity, output folder (and the branch where ``family`` is ambiguous)."""

    family: str
    severity: int
    out_dir: str | Path
    branch: Branch | str | None = None


@dataclass
class _Plan:
    """A variant that still has frames to write, and what is needed to finish its manifest."""

    job: _Job
    manifest: dict[str, Any]
    manifest_path: Path
    hashes: list[str | None]
    todo: list[int]
    resumed: bool
    sequential: bool
    started: float


def generate_variant(sequence: Sequence | str | Path, family: str, severity: int, out_dir: str | Path, *,
                     branch: Branch | str | None = None, seed_policy: SeedPolicy | str = SeedPolicy.SHA256,
                     temporal: TemporalMode | str = TemporalMode.PER_FRAME, workers: int = 1,
                     backend: Backend | str = Backend.FAST, output_channels: OutputChannels | str = OutputChannels.RGB,
                     depth_provider: Any = None, repeat: int = 0, sequence_id: str | None = None,
                     compact_gray_png: bool = True, frame_encoding: FrameEncoding | str = FrameEncoding.AUTO,
                     progress: bool = True, severity_scale: str = "absolute") -> GenerationResult:
    """Write ``sequence`` corrupted by ``family`` at ``severity`` into ``out_dir`` (same layout) + manifest.json.

    A complete output with matching parameters and hashes is reused; an interrupted one is completed (only
    missing frames are computed); an output of different parameters is refused. Frames are written
    atomically, one at a time, by ``workers`` processes. ``temporal``: per_frame (the paper's redraw), fixed
    (one random field for the whole sequence) or evolving (image-space: a field that drifts slowly between key
    draws, see ``temporal_evolving``). Geometry-aware/compound runs with a temporal mode other than per-frame
    carry a state across frames, so they run in order in one process.
    ``compact_gray_png``: a frame whose three channels are equal is stored as a 1-channel PNG (same pixels
    when read as colour, ~3x cheaper to encode); False stores every frame as a 3-channel PNG.
    ``frame_encoding``: PNG compression (pixels identical either way, so not part of the variant's identity;
    recorded in the manifest). :func:`generate_variants` does several variants of one sequence at once.
    """
    return generate_variants(sequence, [VariantSpec(family, severity, out_dir, branch)], seed_policy=seed_policy,
                             temporal=temporal, workers=workers, backend=backend, output_channels=output_channels,
                             depth_provider=depth_provider, repeat=repeat, sequence_id=sequence_id,
                             compact_gray_png=compact_gray_png, frame_encoding=frame_encoding,
                             progress=progress, severity_scale=severity_scale)[0]


def generate_variants(sequence: Sequence | str | Path, variants: list[VariantSpec], *,
                      seed_policy: SeedPolicy | str = SeedPolicy.SHA256,
                      temporal: TemporalMode | str = TemporalMode.PER_FRAME, workers: int = 1,
                      backend: Backend | str = Backend.FAST,
                      output_channels: OutputChannels | str = OutputChannels.RGB, depth_provider: Any = None,
                      repeat: int = 0, sequence_id: str | None = None, compact_gray_png: bool = True,
                      frame_encoding: FrameEncoding | str = FrameEncoding.AUTO,
                      progress: bool = True, severity_scale: str = "absolute") -> list[GenerationResult]:
    """:func:`generate_variant` for several variants of one sequence (results in the order of ``variants``).

    The work is frame-major: each input frame (and its depth) is read once for all variants that still need
    it, and one pool of ``workers`` processes serves every variant. Each variant keeps its own manifest with
    the same reuse / resume / refuse rules; an error in one frame leaves every finished frame on disk and
    every variant whose frames were all written complete. ``severity_scale``: "absolute" (the paper's fog beta
    per metre) or "scene_relative" (fog beta from the sequence's median depth, ``severity_scale`` module).
    """
    from runners.progress import tqdm

    seq = sequence if isinstance(sequence, Sequence) else load_sequence(sequence)
    options = dict(seed_policy=SeedPolicy(seed_policy), temporal=TemporalMode(temporal), backend=Backend(backend),
                   output=OutputChannels(output_channels), depth_provider=depth_provider, repeat=int(repeat),
                   sequence_id=sequence_id or seq.name, compact_gray_png=compact_gray_png,
                   frame_encoding=FrameEncoding(frame_encoding),
                   scale=_scale_of(seq, variants, severity_scale, depth_provider))
    inputs = _input_record(seq)
    prepared = [_prepare(seq, spec, inputs, **options) for spec in variants]
    plans = [p for p in prepared if isinstance(p, _Plan)]
    bar = tqdm(total=sum(len(p.todo) for p in plans), desc=_progress_label(plans), unit="frame",
               disable=not progress or not plans, leave=False)
    try:
        for plan in (p for p in plans if p.sequential):
            state: dict = {}
            for i in plan.todo:
                plan.hashes[i] = _write_one(plan.job, i, state)[1]
                bar.update()
        _run_frame_major([p for p in plans if not p.sequential], workers, bar)
    finally:
        bar.close()
        for plan in plans:  # variants whose frames are all written are finished even if another one failed
            if all(h is not None for h in plan.hashes):
                _finish(plan)
    return [_result(p) if isinstance(p, _Plan) else p for p in prepared]


def _progress_label(plans: list[_Plan]) -> str:
    names = sorted({f"{p.job.family} s{p.job.severity}" for p in plans})
    return names[0] if len(names) == 1 else f"{len(names)} variants"


def _scale_of(seq: Sequence, variants: list[VariantSpec], scale: str, provider: Any) -> tuple[str, float | None]:
    """(severity scale, the scene's median depth when a scene-relative fog needs it)."""
    from runners.corruptions.severity_scale import SeverityScale, fog_component, median_scene_depth

    mode = SeverityScale(scale)
    fogs = [v for v in variants if fog_component(getattr(v.family, "value", v.family))
            and branch_of(getattr(v.family, "value", v.family), v.branch) is not Branch.IMAGE_SPACE]
    if mode is SeverityScale.ABSOLUTE or not fogs:
        return mode.value, None
    return mode.value, median_scene_depth(seq, _with_dataset_depth(provider, seq, Branch.GEOMETRY_AWARE))


def _prepare(seq: Sequence, spec: VariantSpec, inputs: dict[str, Any], *, seed_policy: SeedPolicy,
             temporal: TemporalMode, backend: Backend, output: OutputChannels, depth_provider: Any, repeat: int,
             sequence_id: str, compact_gray_png: bool, frame_encoding: FrameEncoding,
             scale: tuple[str, float | None] = ("absolute", None)) -> _Plan | GenerationResult:
    """Check ``spec``'s folder against its manifest: a reused result, or the plan of the frames still to write."""
    started = time.perf_counter()
    family = getattr(spec.family, "value", spec.family)
    resolved_branch = branch_of(family, spec.branch)
    resolve(resolved_branch, family)  # a family without an implementation: refused here, named
    if resolved_branch is not Branch.CLEAN:
        check_severity(spec.severity, family)
    depth_provider = _with_dataset_depth(depth_provider, seq, resolved_branch)
    out = Path(spec.out_dir).expanduser().resolve()
    from runners.corruptions.severity_scale import family_parameters, physical_parameters

    depth_aware = resolved_branch in (Branch.GEOMETRY_AWARE, Branch.COMPOUND)
    override = family_parameters(family, int(spec.severity), scale[0], scale[1]) if depth_aware else None
    job = _Job(seq, out, resolved_branch, family, int(spec.severity), sequence_id, temporal, repeat, backend,
               output, depth_provider, compact_gray_png, frame_encoding, override)
    parameters = _parameters(job, seed_policy)
    manifest_path = out / MANIFEST_NAME
    existing = _read_manifest(manifest_path)
    if existing is not None and existing.get("parameters") != parameters:
        raise StaleVariantError(f"{manifest_path}: holds a different variant ({existing.get('parameters')}); "
                              f"refusing to mix it with {parameters}")
    if existing is not None and existing.get("input", {}).get("digest") != inputs["digest"]:
        raise GenerationError(f"{manifest_path}: made from different input frames than {seq.root}")
    if existing is not None and _complete_and_valid(existing, seq, out):
        return GenerationResult(out, "reused", 0, len(seq), time.perf_counter() - started, manifest_path)

    manifest = {"manifest_version": MANIFEST_VERSION, "complete": False, "parameters": parameters,
                "input": inputs, "library_versions": library_versions(),
                "frame_encoding": job.frame_encoding.value,
                "frames": len(seq), "output_layout": seq.layout,
                "output_frames": [output_frame_path(seq, out, i).relative_to(out).as_posix() for i in range(len(seq))],
                "seeds": [_frame_seed(job, i) for i in range(len(seq))],
                "severity_scale": scale[0] if depth_aware else None, "scene_median_depth_m": scale[1],
                "physical_parameters": physical_parameters(family, int(spec.severity), override) if depth_aware else None}
    atomic_write_json(manifest_path, manifest)  # marked incomplete until every frame is written
    for stale in out.rglob(".*.tmp"):  # temporary files of writes interrupted by a kill
        stale.unlink(missing_ok=True)

    # Geometry-aware/compound families have one temporal behaviour, a state carried from frame to frame
    # (geometry_aware.TEMPORAL_BEHAVIOUR), which both "fixed" and "evolving" select; image-space modes are stateless.
    sequential = temporal is not TemporalMode.PER_FRAME and resolved_branch in (Branch.GEOMETRY_AWARE,
                                                                                Branch.COMPOUND)
    hashes: list[str | None] = [None] * len(seq)
    # Frames are trusted only under a manifest of the same variant (written before any frame); stateful
    # temporal runs cannot resume mid-sequence, their state is rebuilt from frame 0.
    if existing is not None and not sequential:
        recorded = existing.get("output_sha256") or [None] * len(seq)
        for i in range(len(seq)):
            digest = _existing_good_frame(output_frame_path(seq, out, i))
            hashes[i] = digest if recorded[i] in (None, digest) else None  # a recorded hash must match
    todo = [i for i, h in enumerate(hashes) if h is None]
    return _Plan(job, manifest, manifest_path, hashes, todo, existing is not None, sequential, started)


def _run_frame_major(plans: list[_Plan], workers: int, bar: Any) -> None:
    """Write the pending frames of ``plans`` (no temporal state), one task per input frame for all plans."""
    by_frame: dict[int, list[int]] = {}
    for number, plan in enumerate(plans):
        for i in plan.todo:
            by_frame.setdefault(i, []).append(number)
    tasks = sorted(by_frame.items())
    jobs = tuple(p.job for p in plans)

    def record(outcome: tuple[list[tuple[int, int, str]], Exception | None]) -> None:
        written, error = outcome
        for number, index, digest in written:
            plans[number].hashes[index] = digest
        bar.update(len(written))
        if error is not None:
            raise error

    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            record(_write_frame_for_jobs(jobs, task))
        return
    for job in jobs:
        if job.branch is Branch.IMAGE_SPACE and job.backend is Backend.FAST:
            # Fill tables/caches once here; the forked workers inherit them instead of each rebuilding.
            warm_up(job.family, job.severity, (job.sequence.intrinsics.height, job.sequence.intrinsics.width))
    # fork, so workers inherit the warm caches; they die with this process (worker_pool)
    with worker_pool(workers, mp_context=inheriting_context(), initializer=_init_worker,
                     initargs=(jobs,)) as pool:
        for written in pool.map(_worker, tasks, chunksize=max(1, len(tasks) // (16 * workers))):
            record(written)


def _finish(plan: _Plan) -> None:
    """Copy the sequence's metadata next to the frames and mark the manifest complete (written last)."""
    sequence = plan.job.sequence
    depth_present = sequence.depth_paths is not None and all(p is None or p.is_file() for p in sequence.depth_paths)
    # A variant that never reads depth does not fail on a missing depth file: its copy then has no depth list.
    write_sequence_metadata(sequence, plan.job.out_dir, copy_depth=depth_present or _needs_depth(plan.job))
    plan.manifest.update(complete=True, output_sha256=plan.hashes,
                         elapsed_s=round(time.perf_counter() - plan.started, 3))
    atomic_write_json(plan.manifest_path, plan.manifest)


def _result(plan: _Plan) -> GenerationResult:
    return GenerationResult(plan.job.out_dir, "completed" if plan.resumed else "generated", len(plan.todo),
                            len(plan.job.sequence), time.perf_counter() - plan.started, plan.manifest_path)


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
    per-frame mode (and for image-space families also fixed and evolving) is available for a single frame.
    """
    family = getattr(family, "value", family)
    resolved = branch_of(family, branch)
    mode = TemporalMode(temporal)
    if mode is not TemporalMode.PER_FRAME and resolved in (Branch.GEOMETRY_AWARE, Branch.COMPOUND):
        raise ValueError(f"{resolved.value}/{family}: temporal mode {mode.value!r} needs the preceding frames; "
                         f"use generate_variant")
    depth_provider = _with_dataset_depth(depth_provider, sequence, resolved)
    job = _Job(sequence, Path("."), resolved, family, int(severity), sequence_id or sequence.name, mode,
               int(repeat), Backend(backend), OutputChannels.RGB, depth_provider)
    return corrupt_frame(job, frame_index)


if __name__ == "__main__":  # python -m runners.corruptions.generate --help
    from runners.corruptions.generate_cli import main

    raise SystemExit(main())
