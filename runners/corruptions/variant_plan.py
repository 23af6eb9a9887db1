"""Plan and generate the corrupted variants of one sequence: families x severities into self-describing folders."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from runners.config import DATA_DIR, sequence_folder
from runners.corruptions.depth import default_provider
from runners.corruptions.generate import GenerationResult, VariantSpec, generate_variants, variant_dir
from runners.sequence_io import Sequence
from runners.validation import ParameterError, count
from runners.vocabulary import Branch, Condition, TemporalMode, conditions_for

DEFAULT_VARIANTS_ROOT = DATA_DIR / "corrupted"


@dataclass(frozen=True)
class GenerationPlan:
    """What :func:`run_generation` will write: one folder per condition, all from one (possibly shortened) sequence."""

    sequence: Sequence
    conditions: list[Condition]
    specs: list[VariantSpec]
    temporal: TemporalMode
    repeat: int
    depth_provider: Any
    output_root: Path

    @property
    def needs_depth(self) -> bool:
        return _needs_depth(self.conditions)


def _needs_depth(conditions: Iterable[Condition]) -> bool:
    return any(c.branch in (Branch.GEOMETRY_AWARE, Branch.COMPOUND) for c in conditions)


def plan_generation(sequence: str | Path, families: Iterable[str] | None, severities: Iterable[int], *,
                    sequences: str | Path | None = None, n_frames: int = 0, output_root: str | Path | None = None,
                    temporal: TemporalMode | str = TemporalMode.PER_FRAME, repeat: int = 0,
                    depth_cache: str | Path | None = None) -> GenerationPlan:
    """The variants of ``sequence`` (the first ``n_frames`` frames; 0: all) for ``families`` x ``severities``.

    Folders are ``<output_root>/frames=<n|all>/seq=<name>/branch=…/corruption=…/severity=…/temporal=…/repeat=…``
    (default root ``data/corrupted``). Seeds depend on the sequence name and frame index only, so a shortened
    sequence's frames are the full sequence's first frames, corrupted identically (per-frame mode).
    """
    from runners.preflight import open_sequence

    n_frames = count("n_frames", n_frames)  # not -5 ("all but the last 5", in a folder named frames=-5) or 1.7
    # the entry points' one check (runners.preflight): schema, camera, every frame to corrupt decoded
    seq = open_sequence(sequence_folder(sequence, sequences), max_frames=n_frames or None)
    if n_frames > len(seq):  # a folder named frames=50 must hold 50 frames
        raise ParameterError("n_frames", f"0 (all) or at most the sequence's {len(seq)} frames", n_frames,
                             str(seq.root))
    mode = TemporalMode(temporal)
    root = Path(output_root).expanduser() if output_root else DEFAULT_VARIANTS_ROOT
    root = root / f"frames={int(n_frames) if n_frames else 'all'}"
    conditions = conditions_for(families, severities)
    specs = [VariantSpec(c.family, c.severity, variant_dir(root, seq.name, c.branch, c.family, c.severity, mode,
                                                          repeat), c.branch) for c in conditions]
    provider = default_provider(seq, depth_cache) if _needs_depth(conditions) else None
    return GenerationPlan(seq, conditions, specs, mode, int(repeat), provider, root)


def run_generation(plan: GenerationPlan, workers: int = 1, progress: bool = True,
                   severity_scale: str = "absolute") -> list[GenerationResult]:
    """Generate (reuse, or complete) every planned variant. Depth is computed by the workers, once per frame for
    all variants (generation reads each frame's inputs once), and cached by the plan's provider.
    ``severity_scale``: "absolute" (the paper's fog) or "scene_relative" (``runners.corruptions.severity_scale``)."""
    return generate_variants(plan.sequence, plan.specs, temporal=plan.temporal, repeat=plan.repeat,
                             workers=workers, depth_provider=plan.depth_provider, progress=progress,
                             severity_scale=severity_scale)
