"""The live study of one sequence: plan the grid, then corrupt -> track -> evaluate, resumably.

Sequences: the embedded procedural courtyard (``runners.synthetic_scene``, needs no download), the KITTI 07
head and the TUM fr1_xyz head of ``../shared/sequences``. Grid: clean + the paper's 23 families
(13 image-space, 7 geometry-aware, 3 compound) x the planned severities, both embedded trackers, the
planned seeds. A seed fixes the tracker's RANSAC draws *and*, for corruptions that are stochastic on
this sequence (probed: two repeats of frame 0 differ), the corruption repeat, so both trackers of one
seed see the same corrupted frames (the pairing the bootstrap keeps). Deterministic corruptions are
generated once and tracked with every seed.

Layout under ``<live root>/<study id>/`` (study id = sequence + what changes the input frames):
``sequence/<name>/`` the tracked base sequence, ``variants/...`` corrupted copies
(``generate.variant_dir``), ``depth/`` cached depth, ``runs/<temporal>/seq=.../`` run records
(``runners.sweep``), ``run_table_<temporal>.csv`` the live-study page's evaluated table (written by
``analysis.live.live_results``) and ``plan_<temporal>.json``; another page evaluating a grid in the same folder
writes ``run_table_<temporal>__<page>.csv`` / ``plan_<temporal>__<page>.json`` (``StudyPaths.page``).
Every step skips finished work, so an interrupted study resumes where it stopped.
"""
from __future__ import annotations

import shutil
import tempfile
from concurrent.futures import as_completed
from dataclasses import asdict, dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import pandas as pd

from runners.atomic_io import atomic_write_json
from runners.config import DATA_DIR, resolve_inputs
from runners.corruptions.depth import default_provider
from runners.corruptions.registry import PAPER_COMPOUND, PAPER_GEOMETRY_AWARE, PAPER_IMAGE_SPACE
from runners.progress import tqdm
from runners.run_identity import OWNED_ROOT_SUPERSEDES
from runners.synthetic_scene import DEFAULT_SEQUENCE_NAME, SceneConfig, write_sequence
from runners.vocabulary import (
    CLEAN_CONDITION,
    CLEAN_CORRUPTION,
    CLEAN_SEVERITY,
    SEVERITIES,
    Branch,
    Condition,
    TemporalMode,
    check_severity,
)

LIVE_ROOT = DATA_DIR / "live"
DEFAULT_TRACKERS: tuple[str, ...] = ("sparse_vo", "flow_vo")
PROBE_SEVERITY = 3


class LiveSequence(str, Enum):
    """Sequences the live study knows; values are the config strings (and shared folder names)."""

    SYNTHETIC = DEFAULT_SEQUENCE_NAME
    KITTI_07_HEAD = "kitti_07_head160"
    TUM_FR1_XYZ_HEAD = "tum_fr1_xyz_head90"


# Families of the temporal-coherence comparison: noise, blur and weather (branch, family).
COHERENCE_FAMILIES: dict[str, tuple[tuple[str, str], ...]] = {
    "noise": (("image_space", "gaussian_noise"), ("image_space", "shot_noise"), ("image_space", "impulse_noise"),
              ("geometry_aware", "iso_noise"), ("geometry_aware", "low_light")),
    "blur": (("image_space", "motion_blur"), ("geometry_aware", "near_focus"), ("geometry_aware", "far_focus")),
    "weather": (("image_space", "snow"), ("image_space", "frost"), ("geometry_aware", "rain"),
                ("geometry_aware", "fog"), ("compound", "rain+contrast"), ("compound", "fog+contrast")),
}


def paper_families() -> tuple[tuple[str, str], ...]:
    """The paper's 23 families as (branch, family)."""
    return tuple([(Branch.IMAGE_SPACE.value, f.value) for f in PAPER_IMAGE_SPACE]
                 + [(Branch.GEOMETRY_AWARE.value, f) for f in PAPER_GEOMETRY_AWARE]
                 + [(Branch.COMPOUND.value, f) for f in PAPER_COMPOUND])


def coherence_families(groups: tuple[str, ...] = tuple(COHERENCE_FAMILIES)) -> tuple[tuple[str, str], ...]:
    """(branch, family) of the named coherence groups, in group order."""
    unknown = [g for g in groups if g not in COHERENCE_FAMILIES]
    if unknown:
        raise ValueError(f"unknown coherence group(s) {unknown}; known: {sorted(COHERENCE_FAMILIES)}")
    return tuple(pair for group in groups for pair in COHERENCE_FAMILIES[group])


@dataclass(frozen=True)
class LivePlan:
    """Everything that defines one live study (notebook parameters map 1:1 onto these fields)."""

    sequence: str = LiveSequence.SYNTHETIC.value
    n_frames: int | None = None                 # head of a shared sequence (None: all its frames)
    scene: Mapping[str, Any] = field(default_factory=dict)  # SceneConfig overrides for the synthetic sequence
    families: tuple[tuple[str, str], ...] = field(default_factory=paper_families)
    severities: tuple[int, ...] = SEVERITIES
    trackers: tuple[str, ...] = DEFAULT_TRACKERS
    tracker_config: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)  # per-tracker parameters
    # a tracker named here runs only on clean + these families (a reduced grid for a slower tracker)
    tracker_families: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    seeds: tuple[int, ...] = (0, 1, 2)
    temporal: str = TemporalMode.PER_FRAME.value
    include_clean: bool = True
    timeout_s: float | None = 300.0
    memory_limit_mb: int | None = 4096
    workers: int = 2
    # how runs start: "warm" (forks of workers that imported the trackers once) or "fresh" (an interpreter
    # per run, the pipeline before issue 15); same run records either way (runners.sweep.Launcher)
    launcher: str = "warm"
    # "streamed": one warm pool corrupts and tracks at once (runners.live_pipeline); "phased": depth, then
    # every variant, then every run, each in a pool of its own (before issue 15)
    pipeline: str = "streamed"

    def __post_init__(self) -> None:
        object.__setattr__(self, "families", tuple((str(b), str(f)) for b, f in self.families))
        from runners.validation import count, positive_number, seed_list

        # checked at the door (issue 14): no "012" -> seeds 0, 1, 2, no 1.7 -> 1, no negative limit or length
        object.__setattr__(self, "severities", tuple(count("severities item", s, minimum=1) for s in self.severities))
        object.__setattr__(self, "seeds", tuple(sorted(set(seed_list("seeds", self.seeds)))))
        count("n_frames", self.n_frames, optional=True)
        positive_number("timeout_s", self.timeout_s)
        positive_number("memory_limit_mb", self.memory_limit_mb)
        count("workers", self.workers, minimum=1)
        object.__setattr__(self, "trackers", tuple(self.trackers))
        self._reduce_tracker_families()
        TemporalMode(self.temporal)
        from runners.sweep import Launcher

        object.__setattr__(self, "launcher", Launcher(self.launcher).value)
        if self.pipeline not in PIPELINES:
            raise ValueError(f"LivePlan: pipeline must be one of {sorted(PIPELINES)}, got {self.pipeline!r}")
        if not self.seeds or not self.trackers:
            raise ValueError("LivePlan: needs at least one seed and one tracker")
        from runners.adapters.registry import kind_of_named_tracker

        for tracker in self.trackers:
            kind_of_named_tracker(tracker)  # an unknown name: UnknownTrackerError naming the known ones
        for severity in self.severities:
            check_severity(severity, "LivePlan severities")  # SeverityError (a ValueError) naming the value
        from runners.vocabulary import branch_of

        for branch, family in self.families:
            branch_of(family, branch)  # unknown family or wrong branch: ValueError naming both
        if self.sequence == LiveSequence.SYNTHETIC.value:
            self.scene_config()  # validates the overrides

    def _reduce_tracker_families(self) -> None:
        """Keep, per tracker with a reduced grid, the planned ones of its families (a name that is no family at
        all is an error); a tracker that is not planned has nothing to reduce."""
        planned = {family for _, family in self.families}
        known = planned | {family for _, family in paper_families()}
        reduced = {}
        for tracker, families in dict(self.tracker_families).items():
            unknown = sorted(set(map(str, families)) - known)
            if unknown:
                raise ValueError(f"LivePlan: tracker_families[{tracker!r}] names unknown families {unknown}")
            if tracker in self.trackers:
                reduced[str(tracker)] = tuple(str(f) for f in families if str(f) in planned)
        object.__setattr__(self, "tracker_families", reduced)

    @property
    def needs_depth(self) -> bool:
        """Whether any planned family reads metric depth (the family table's ``needs_depth``, not its branch)."""
        from runners.corruptions.implementations import needs_depth

        return any(needs_depth(Branch(branch), family) for branch, family in self.families)

    def scene_config(self) -> SceneConfig:
        return SceneConfig(**dict(self.scene))

    @property
    def study_id(self) -> str:
        """Folder name: the sequence plus what changes its frames (resolution, length, scene seed, then every
        other scene field that differs from its default, e.g. ``_route-figure_eight_n_boxes-40``: a study on
        the default scene keeps the folder name it always had)."""
        if self.sequence == LiveSequence.SYNTHETIC.value:
            c = self.scene_config()
            defaults = SceneConfig().record()
            named = ("width", "height", "n_frames", "seed")
            extra = "".join(f"_{k}-{v}" for k, v in sorted(c.record().items())
                            if k not in named and v != defaults.get(k))
            return f"{self.sequence}__{c.width}x{c.height}_f{c.n_frames}_seed{c.seed}{extra}"
        return f"{self.sequence}__f{self.n_frames}" if self.n_frames else f"{self.sequence}__all"

    def conditions(self) -> list[Condition]:
        """Clean (if planned) then every family x severity, in plan order."""
        out = [Condition(Branch.CLEAN, CLEAN_CONDITION, CLEAN_SEVERITY)] if self.include_clean else []
        out += [Condition(Branch(b), f, s) for b, f in self.families for s in self.severities]
        return out

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["families"] = [list(pair) for pair in self.families]
        return data

    @classmethod
    def from_parameters(cls, **parameters: Any) -> "LivePlan":
        """Build from notebook literals (families as [[branch, family], ...] or 'paper' / a coherence group)."""
        families = parameters.pop("families", "paper")
        if families == "paper":
            families = paper_families()
        elif isinstance(families, str):
            families = coherence_families(tuple(g.strip() for g in families.split(",")))
        return cls(families=tuple(tuple(pair) for pair in families), **parameters)


@dataclass(frozen=True)
class StudyPaths:
    """Where one study keeps its inputs and outputs.

    Pages that share a study folder share its run records (finished runs are reused), but each keeps its own run
    table and plan: ``page`` names them ("" for the live-study page, the table other pages such as ``live_trust``
    read). Without it the coherence page, evaluating a smaller grid in the same folder, replaced the live-study
    page's table, and the trust page read that grid instead (no ORB-SLAM3 on the procedural scene).
    """

    root: Path
    temporal: str
    page: str = ""

    @property
    def sequence_root(self) -> Path:
        return self.root / "sequence"

    @property
    def variants(self) -> Path:
        return self.root / "variants"

    @property
    def depth(self) -> Path:
        return self.root / "depth"

    @property
    def runs(self) -> Path:
        return self.root / "runs" / self.temporal

    @property
    def _page_suffix(self) -> str:
        return f"__{self.page}" if self.page else ""

    @property
    def run_table(self) -> Path:
        return self.root / f"run_table_{self.temporal}{self._page_suffix}.csv"

    @property
    def plan(self) -> Path:
        return self.root / f"plan_{self.temporal}{self._page_suffix}.json"


def study_paths(plan: LivePlan, live_root: str | Path | None = LIVE_ROOT, page: str = "") -> StudyPaths:
    """The study's folders under ``live_root`` (empty / None: ``data/live``); ``page``: whose table and plan."""
    if page and not page.replace("_", "").isalnum():
        raise ValueError(f"study_paths: page must be letters, digits and underscores, got {page!r}")
    return StudyPaths(Path(live_root or LIVE_ROOT) / plan.study_id, plan.temporal, page)


def plan_summary(plan: LivePlan) -> pd.DataFrame:
    """The plan as a one-column table (what a page states about its grid, from the plan itself)."""
    conditions = plan.conditions()
    frames = plan.scene_config().n_frames if plan.sequence == LiveSequence.SYNTHETIC.value else plan.n_frames
    rows = {
        "sequence": plan.sequence, "study id": plan.study_id, "frames tracked": frames or "all",
        "families": len(plan.families), "severities": ", ".join(map(str, plan.severities)),
        "conditions (incl. clean)": len(conditions), "trackers": ", ".join(plan.trackers),
        "seeds": ", ".join(map(str, plan.seeds)), "temporal mode": plan.temporal,
        "runs planned": len(plan.seeds) * sum(
            sum(c.branch is Branch.CLEAN or t not in plan.tracker_families or c.family in plan.tracker_families[t]
                for c in conditions) for t in plan.trackers),
        "workers": plan.workers, "timeout per run [s]": plan.timeout_s,
    }
    for tracker, families in plan.tracker_families.items():
        rows[f"{tracker}: reduced grid"] = "clean + " + ", ".join(families)
    if plan.sequence == LiveSequence.SYNTHETIC.value:
        config = plan.scene_config()
        rows["resolution"] = f"{config.width}x{config.height} at {config.fps:g} Hz"
    return pd.DataFrame({"value": [str(v) for v in rows.values()]}, index=list(rows))


def plans_side_by_side(plans: Mapping[str, LivePlan]) -> pd.DataFrame:
    """Several plans' ``plan_summary`` as one table, a column per label (a page that compares two grids).

    A row one plan lacks (a reduced grid the other has) reads "-": not applicable, never a value borrowed
    from the other plan."""
    columns = {label: plan_summary(plan)["value"] for label, plan in plans.items()}
    return pd.concat(columns, axis=1, sort=False).fillna("-")


# ------------------------------------------------------------------------------------------ base sequence
def prepare_base_sequence(plan: LivePlan, paths: StudyPaths, sequences_dir: str | Path | None = None,
                          progress: bool = True) -> Path:
    """Render (synthetic) or copy the head of a shared sequence into ``paths.sequence_root/<name>``."""
    from runners.preflight import open_sequence
    from runners.sequence_io import SequenceError, copy_sequence

    target = paths.sequence_root / plan.sequence
    if plan.sequence == LiveSequence.SYNTHETIC.value:
        return write_sequence(target, plan.scene_config(), progress=progress)
    marker = target / ".live_base.json"
    if marker.is_file():
        return target
    source_root = Path(sequences_dir) if sequences_dir else resolve_inputs().sequences
    if source_root is None or not (Path(source_root) / plan.sequence).is_dir():
        raise FileNotFoundError(f"sequence {plan.sequence!r} not found under {source_root} (give sequences_dir, "
                                "set FOD_SEQUENCES, or use the embedded synthetic sequence)")
    # the entry points' one check (runners.preflight): bad input is refused here, named, before any work
    head = open_sequence(Path(source_root) / plan.sequence, max_frames=plan.n_frames or None)
    if target.exists():
        shutil.rmtree(target)  # an interrupted copy (no marker): start it again
    copy_sequence(head, target)
    copy = open_sequence(target)  # marked complete only once it passes the trackers' own check, every frame
    if len(copy) != len(head):
        raise SequenceError(f"{target}: the copy lists {len(copy)} frames, expected {len(head)}")
    atomic_write_json(marker, {"source": str(head.root), "n_frames": len(head), "layout": copy.layout,
                               "camera_source": copy.camera_source})
    return target


class _ProbeDepth:
    """A constant 10 m depth: enough to ask whether a family's output depends on its seed."""

    name = "probe_constant"

    def parameters(self) -> dict[str, Any]:
        return {"provider": self.name, "depth_m": 10.0}

    def depth(self, sequence, frame_index: int):
        import numpy as np

        return np.full((sequence.intrinsics.height, sequence.intrinsics.width), 10.0, np.float32)


# ------------------------------------------------------------------------------------------ variants
def _variant_folder(plan: LivePlan, paths: StudyPaths, condition: Condition, repeat: int) -> Path:
    from runners.corruptions.generate import variant_dir

    return variant_dir(paths.variants, plan.sequence, condition.branch, condition.family, condition.severity,
                       plan.temporal, repeat)


def _generate(base: str, family: str, branch: str, severity: int, out_dir: str, temporal: str, repeat: int,
              sequence_id: str, depth_root: str) -> tuple[str, str]:
    """One variant (runs in a worker process); returns (folder, generation status)."""
    from runners.corruptions.generate import StaleVariantError, generate_variant
    from runners.sequence_io import load_sequence

    sequence = load_sequence(base)
    provider = default_provider(sequence, depth_root) \
        if branch in (Branch.GEOMETRY_AWARE.value, Branch.COMPOUND.value) else None
    def generate():
        return generate_variant(sequence, family, severity, out_dir, branch=branch, temporal=temporal,
                                repeat=repeat, sequence_id=sequence_id, depth_provider=provider, progress=False)

    try:
        result = generate()
    except StaleVariantError:
        # Made by an earlier version of the corruption code: regenerate it. The sweep then sees the new
        # variant's identity in its input digest and re-runs the trackers on it (runners.sweep.inputs_changed).
        shutil.rmtree(out_dir)
        result = generate()
        return out_dir, f"regenerated ({result.status})"
    return out_dir, result.status


def probe_stochastic(plan: LivePlan, base: Path, paths: StudyPaths) -> dict[tuple[str, str], bool]:
    """Per planned family: do two corruption repeats of the first two frames differ on this sequence?

    Depth is a constant stand-in here (the question is only whether the seed matters), so the probe is
    cheap and never writes the study's depth cache.
    """
    from runners.corruptions.generate import generate_variant
    from runners.sequence_io import load_sequence, read_image

    sequence = load_sequence(base).head(2)
    found: dict[tuple[str, str], bool] = {}
    with tempfile.TemporaryDirectory(prefix="live-probe-") as scratch:
        for branch, family in plan.families:
            frames = []
            for repeat in (0, 1):
                out = Path(scratch) / f"{branch}-{family}-{repeat}"
                generate_variant(sequence, family, PROBE_SEVERITY, out, branch=branch, temporal=plan.temporal,
                                 repeat=repeat, sequence_id=plan.sequence, depth_provider=_ProbeDepth(),
                                 progress=False)
                frames.append([read_image(out / sequence.relative_frame_path(i).with_suffix(".png"), "unchanged")
                               .tobytes() for i in range(len(sequence))])
            found[(branch, family)] = frames[0] != frames[1]
    return found


def cached_probe(plan: LivePlan, base: Path, paths: StudyPaths) -> dict[tuple[str, str], bool]:
    """``probe_stochastic`` remembered in ``stochastic_<temporal>.json``; only unprobed families are probed."""
    import json

    cache = paths.root / f"stochastic_{plan.temporal}.json"
    known: dict[str, bool] = json.loads(cache.read_text()) if cache.is_file() else {}
    missing = tuple(pair for pair in plan.families if "/".join(pair) not in known)
    if missing:
        found = probe_stochastic(replace(plan, families=missing), base, paths)
        known.update({"/".join(pair): bool(value) for pair, value in found.items()})
        atomic_write_json(cache, known)
    return {pair: known["/".join(pair)] for pair in plan.families}


@dataclass(frozen=True)
class PlannedVariant:
    """One input folder of the grid: a condition, the corruption repeat and the seeds tracked on it."""

    condition: Condition
    repeat: int
    seeds: tuple[int, ...]
    folder: Path


def plan_variants(plan: LivePlan, base: Path, paths: StudyPaths,
                  stochastic: Mapping[tuple[str, str], bool]) -> list[PlannedVariant]:
    """Clean uses the base folder; a stochastic family gets one repeat per seed, a deterministic one repeat 0."""
    planned = []
    for condition in plan.conditions():
        if condition.branch is Branch.CLEAN:
            planned.append(PlannedVariant(condition, 0, plan.seeds, base))
        elif stochastic[(condition.branch.value, condition.family)]:
            planned += [PlannedVariant(condition, seed, (seed,), _variant_folder(plan, paths, condition, seed))
                        for seed in plan.seeds]
        else:
            planned.append(PlannedVariant(condition, 0, plan.seeds, _variant_folder(plan, paths, condition, 0)))
    return planned


def _pool(workers: int):
    """The sweep's process pool (``runners.worker_pool``): forkserver workers that die with this process."""
    from runners.worker_pool import worker_pool

    return worker_pool(workers)


def _depth_of_frame(base: str, depth_root: str, index: int) -> int:
    from runners.sequence_io import load_sequence

    sequence = load_sequence(base)
    default_provider(sequence, depth_root).depth(sequence, index)
    return index


def warm_depth_cache(plan: LivePlan, base: Path, paths: StudyPaths, progress: bool = True) -> int:
    """Compute the plane-sweep depth of every frame once (sequences without depth maps, when a family needs it).

    Without this, parallel variant workers would each recompute the same frames' depth. Returns the
    number of frames whose depth is cached (0 when the sequence has its own depth or nothing needs it).
    """
    from runners.sequence_io import load_sequence

    sequence = load_sequence(base)
    if sequence.depth_paths is not None or not plan.needs_depth:
        return 0
    with _pool(plan.workers) as pool:
        futures = [pool.submit(_depth_of_frame, str(base), str(paths.depth), i) for i in range(len(sequence))]
        for future in tqdm(as_completed(futures), total=len(futures), desc="depth (plane sweep)", unit="frame",
                           disable=not progress):
            future.result()
    return len(sequence)


def generate_variants(plan: LivePlan, base: Path, paths: StudyPaths, variants: list[PlannedVariant],
                      progress: bool = True) -> pd.DataFrame:
    """Generate (or reuse) every corrupted folder, ``plan.workers`` variants at a time; one row per variant."""
    todo = [v for v in variants if v.condition.branch is not Branch.CLEAN]
    rows = []
    warm_depth_cache(plan, base, paths, progress)
    with _pool(plan.workers) as pool:
        futures = {pool.submit(_generate, str(base), v.condition.family, v.condition.branch.value,
                               v.condition.severity, str(v.folder), plan.temporal, v.repeat, plan.sequence,
                               str(paths.depth)): v for v in todo}
        for future in tqdm(as_completed(futures), total=len(futures), desc="corrupting", unit="variant",
                           disable=not progress):
            variant = futures[future]
            _, status = future.result()
            rows.append({"branch": variant.condition.branch.value, "condition": variant.condition.family,
                         "severity": variant.condition.severity, "repeat": variant.repeat,
                         "folder": str(variant.folder), "status": status})
    return pd.DataFrame(rows, columns=["branch", "condition", "severity", "repeat", "folder", "status"])


# ------------------------------------------------------------------------------------------ tracking
def tracker_specs(plan: LivePlan) -> list:
    """Embedded-adapter specs of the planned trackers (one cv2 thread each; the pool gives parallelism)."""
    from runners.adapters.base import TrackerSpec
    from runners.adapters.registry import kind_of_named_tracker

    return [TrackerSpec(name, kind_of_named_tracker(name), {"threads": 1, **({"config": dict(plan.tracker_config[name])}
                                                             if plan.tracker_config.get(name) else {})})
            for name in plan.trackers]


def build_live_grid(plan: LivePlan, variants: list[PlannedVariant]) -> list:
    """Sweep entries: each variant x tracker x the seeds tracked on it (run keys are unique)."""
    from runners.sweep import Variant, build_grid

    grid = []
    for variant in variants:
        clean = variant.condition.branch is Branch.CLEAN
        sweep_variant = Variant(variant.folder, plan.sequence, CLEAN_CORRUPTION if clean else variant.condition.family,
                                CLEAN_SEVERITY if clean else variant.condition.severity, variant.condition.branch.value)
        specs = [spec for spec in tracker_specs(plan) if clean or spec.name not in plan.tracker_families
                 or variant.condition.family in plan.tracker_families[spec.name]]
        grid += build_grid([sweep_variant], specs, variant.seeds)
    keys = [entry.key for entry in grid]
    if len(set(keys)) != len(keys):
        raise ValueError("live grid: two entries share a run key (a family planned twice?)")
    return sorted(grid, key=lambda entry: entry.key)


def run_live_study(plan: LivePlan, live_root: str | Path | None = LIVE_ROOT, *,
                   sequences_dir: str | Path | None = None,
                   progress: bool = True, page: str = "") -> dict[str, Any]:
    """Corrupt -> track the whole plan (resuming finished work); returns paths, tables, run ids, timings.

    Evaluating the records is the consumer's step: ``analysis.live.live_results.run_and_evaluate``.
    ``page``: which page's plan file this is (``StudyPaths``).
    """
    import time


    paths = study_paths(plan, live_root, page)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    base = prepare_base_sequence(plan, paths, sequences_dir or None, progress)
    timings["base_s"] = time.perf_counter() - started
    atomic_write_json(paths.plan, {"plan": plan.as_dict(), "study_id": plan.study_id, "base": str(base)})
    step = time.perf_counter()
    stochastic = cached_probe(plan, base, paths)
    variants = plan_variants(plan, base, paths, stochastic)
    limits = study_limits(plan)
    generated, sweep = PIPELINES[plan.pipeline](plan, base, paths, variants, limits, progress, timings)
    grid = build_live_grid(plan, variants)
    timings["corrupt_track_s"] = time.perf_counter() - step
    timings["total_s"] = time.perf_counter() - started
    from runners.sweep import refused_run_ids

    return {"paths": paths, "base": base, "stochastic": stochastic, "variants": generated, "sweep": sweep,
            "run_ids": {entry.key.run_id for entry in grid} - refused_run_ids(sweep), "timings": timings}


def study_limits(plan: LivePlan):
    """The ``RunLimits`` of the study's runs (its timeout and memory limit)."""
    from runners.adapters.runner import RunLimits

    return RunLimits(timeout_s=plan.timeout_s,
                     memory_limit_bytes=int(plan.memory_limit_mb * 2**20) if plan.memory_limit_mb else None)


def _phased(plan: LivePlan, base: Path, paths: StudyPaths, variants: list[PlannedVariant], limits, progress: bool,
            timings: dict[str, float]):
    """Every variant first (after a depth pass), then every run: the pipeline before issue 15."""
    import time

    from runners.sweep import run_sweep

    step = time.perf_counter()
    generated = generate_variants(plan, base, paths, variants, progress)
    timings["corrupt_s"] = time.perf_counter() - step
    step = time.perf_counter()
    sweep = run_sweep(build_live_grid(plan, variants), paths.runs, workers=plan.workers, limits=limits,
                      progress=progress, launcher=plan.launcher, supersede=OWNED_ROOT_SUPERSEDES)
    timings["track_s"] = time.perf_counter() - step
    return generated, sweep


def _streamed(plan: LivePlan, base: Path, paths: StudyPaths, variants: list[PlannedVariant], limits,
              progress: bool, timings: dict[str, float]):
    """Corrupt and track at once in one warm pool (``runners.live_pipeline``)."""
    from runners.live_pipeline import StudyTasks, run_streamed

    tasks = StudyTasks(grid=lambda some: build_live_grid(plan, some), trackers=tuple(tracker_specs(plan)),
                       generate=_generate, depth_of_frame=_depth_of_frame)
    return run_streamed(plan, base, paths, variants, limits, tasks, progress)


# How the study corrupts and tracks (LivePlan.pipeline): name -> (plan, base, paths, variants, limits, progress,
# timings) -> (variants table, sweep summary table).
PIPELINES = {"streamed": _streamed, "phased": _phased}


def with_temporal(plan: LivePlan, temporal: str, families: tuple[tuple[str, str], ...] | None = None) -> LivePlan:
    """The same study with another temporal mode (and optionally other families); clean is not repeated."""
    return replace(plan, temporal=TemporalMode(temporal).value, include_clean=False,
                   families=plan.families if families is None else families)
