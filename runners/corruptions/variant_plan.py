"""Plan and generate the corrupted variants of one sequence: families x severities into self-describing folders."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from runners.config import DATA_DIR, resolve_inputs
from runners.corruptions.depth import default_provider
from runners.corruptions.generate import GenerationResult, VariantSpec, generate_variants, variant_dir
from runners.corruptions.registry import Branch, Condition, TemporalMode, conditions_for
from runners.sequence_io import Sequence, load_sequence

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
        return any(c.branch in (Branch.GEOMETRY_AWARE, Branch.COMPOUND) for c in self.conditions)


def sequence_path(sequences: str | Path | None, sequence: str | Path) -> Path:
    """``sequence`` itself when it is a folder, else ``<sequences>/<sequence>`` ($FOD_SEQUENCES or ../shared)."""
    direct = Path(sequence).expanduser()
    if direct.is_dir():
        return direct
    root = resolve_inputs(sequences=sequences or None).sequences
    if root is None:
        raise FileNotFoundError(f"{sequence}: not a folder, and no sequences folder is configured "
                                f"(pass `sequences` or set $FOD_SEQUENCES)")
    path = root / str(sequence)
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: sequence folder not found")
    return path


def plan_generation(sequence: str | Path, families: Iterable[str] | None, severities: Iterable[int], *,
                    sequences: str | Path | None = None, n_frames: int = 0, output_root: str | Path | None = None,
                    temporal: TemporalMode | str = TemporalMode.PER_FRAME, repeat: int = 0,
                    depth_cache: str | Path | None = None) -> GenerationPlan:
    """The variants of ``sequence`` (the first ``n_frames`` frames; 0: all) for ``families`` x ``severities``.

    Folders are ``<output_root>/frames=<n|all>/seq=<name>/branch=…/corruption=…/severity=…/temporal=…/repeat=…``
    (default root ``data/corrupted``). Seeds depend on the sequence name and frame index only, so a shortened
    sequence's frames are the full sequence's first frames, corrupted identically (per-frame mode).
    """
    seq = load_sequence(sequence_path(sequences, sequence))
    if n_frames:
        seq = seq.head(int(n_frames))
    mode = TemporalMode(temporal)
    root = Path(output_root).expanduser() if output_root else DEFAULT_VARIANTS_ROOT
    root = root / f"frames={int(n_frames) if n_frames else 'all'}"
    conditions = conditions_for(families, severities)
    specs = [VariantSpec(c.family, c.severity, variant_dir(root, seq.name, c.branch, c.family, c.severity, mode,
                                                          repeat), c.branch) for c in conditions]
    needs_depth = any(c.branch in (Branch.GEOMETRY_AWARE, Branch.COMPOUND) for c in conditions)
    provider = default_provider(seq, depth_cache) if needs_depth else None
    return GenerationPlan(seq, conditions, specs, mode, int(repeat), provider, root)


def run_generation(plan: GenerationPlan, workers: int = 1, progress: bool = True) -> list[GenerationResult]:
    """Generate (reuse, or complete) every planned variant; depth is computed first, once per frame, and cached."""
    from tqdm.auto import tqdm

    if plan.depth_provider is not None:
        for index in tqdm(range(len(plan.sequence)), desc="depth", unit="frame", disable=not progress, leave=False):
            plan.depth_provider.depth(plan.sequence, index)
    return generate_variants(plan.sequence, plan.specs, temporal=plan.temporal, repeat=plan.repeat,
                             workers=workers, depth_provider=plan.depth_provider, progress=progress)
