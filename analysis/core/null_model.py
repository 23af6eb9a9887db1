"""What an estimate that knows nothing about the route scores: a null distribution per evaluated sequence.

The APE ratio (``analysis.core.degeneracy``) is 0 for a perfect estimate and about 1 for a constant one, but
what a *plausible* estimate without knowledge of the route scores depends on the route's shape and length:
on a short or straight sequence a trivial estimate can score well below 0.5. So the line between
"informative" and "no information" is drawn from the sequence's own ground truth, not fixed:

- ``shuffled_steps`` (random draws): the route's own frame-to-frame motions (SE(3) increments, so step lengths
  and turn increments together) composed in shuffled order. Plausible vehicle or hand-held motion with the
  true speeds and turn rates, but no knowledge of this route.
- ``random_walk`` (random draws): the route's step lengths in shuffled order, each in a random direction within
  the route's plane of motion.
- ``straight_line``: a straight line travelled at the route's mean speed.

The route played backwards is not among them, although it needs no tracking: it is made of the true positions, so
it knows the route's shape, and on a route that revisits itself (a loop, a figure-eight, a hand-held
back-and-forth) it lands on nearly the right place at every time stamp. On the long live page's 600-frame
figure-eight it scored an APE ratio of 0.004, so every run that covered the whole route was "no better than no
information", the clean ones included. A null must know nothing about the route; this one knew all of it but the
direction.

Every null estimate is evaluated like a run: evo's nearest-time association and evo's Umeyama alignment (with
scale for Sim(3); as stacked-array equations, ``analysis.core.pose_arrays``, tested equal to evo's), translation-
part APE RMSE over the no-information APE of the associated ground truth. The draws are seeded; a model is cached under the
digest of the ground-truth rows it was computed on, the convention, the draw count, the seed and this code.
A run is compared with the null of the ground-truth span it was associated with (``span_rows``), quantised
so that runs covering the same stretch share one model: for runs that cover their sequence, that is one model
per sequence.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from analysis.core import record_cache
from analysis.core.convention import DEFAULT_CONVENTION, Alignment, EvaluationConvention, convention_from
from analysis.core.pose_arrays import matching_time_indices, se3_from_tum, umeyama_alignment
from runners.atomic_io import sha256_bytes
from runners.code_version import source_code_version
from runners.config import cache_dir

NULL_SCHEMA = "failure-or-drift/null-model/1"
DEFAULT_DRAWS = 200
DEFAULT_SEED = 0
NULL_WORKERS = 2  # processes computing a table's missing nulls (the build's 2 cores)
SPAN_STEPS = 200  # spans are quantised to 1/200 of the sequence: runs over the same stretch share one null
MIN_NULL_POSES = 6
REPORTED_QUANTILES: tuple[float, ...] = (0.01, 0.05, 0.5)

# Columns a run table gets from its null (``attach_nulls``): the null's reported quantiles (the lowest over the
# random families), the best deterministic trivial estimate, and the share of draws that score as well as the
# run or better (the highest over the random families).
NULL_COLUMNS: tuple[str, ...] = ("null_q01", "null_q05", "null_median", "null_trivial_min", "null_share",
                                 "null_draws")


class NullEstimate(str, Enum):
    """The estimates that carry no information about the route."""

    SHUFFLED_STEPS = "shuffled_steps"
    RANDOM_WALK = "random_walk"
    STRAIGHT_LINE = "straight_line"


def _compose(first: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """``first``, ``first @ steps[0]``, ``first @ steps[0] @ steps[1]``, ...: a prefix product in log2(n) batched
    matrix products (Hillis-Steele scan) instead of n sequential ones."""
    prefix = steps.copy()
    shift = 1
    while shift < len(prefix):
        prefix[shift:] = prefix[:-shift] @ prefix[shift:]
        shift *= 2
    return np.concatenate([first[np.newaxis], first @ prefix])


@dataclass(frozen=True)
class Route:
    """A ground-truth span and its frame-to-frame motions, computed once for all of its draws."""

    gt: np.ndarray     # (n, 8) TUM rows
    first: np.ndarray  # (4, 4) first pose
    steps: np.ndarray  # (n - 1, 4, 4) body-frame increments: step length and turn together

    @classmethod
    def of(cls, gt: np.ndarray) -> "Route":
        poses = se3_from_tum(gt)
        return cls(gt, poses[0], np.linalg.inv(poses[:-1]) @ poses[1:])


def _shuffled_steps(route: Route, rng: np.random.Generator) -> np.ndarray:
    return _compose(route.first, route.steps[rng.permutation(len(route.steps))])[:, :3, 3]


def _random_walk(route: Route, rng: np.random.Generator) -> np.ndarray:
    """The route's step lengths in shuffled order, each in a uniformly random direction within the route's own
    plane of motion (its two principal axes): no memory of heading at all."""
    positions = route.gt[:, 1:4]
    lengths = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    _, _, axes = np.linalg.svd(positions - positions.mean(axis=0), full_matrices=False)
    angle = rng.uniform(0.0, 2 * np.pi, len(lengths))
    steps = (np.cos(angle)[:, None] * axes[0] + np.sin(angle)[:, None] * axes[1]) * rng.permutation(lengths)[:, None]
    return np.vstack([positions[:1], positions[0] + np.cumsum(steps, axis=0)])


def _straight_line(route: Route, rng: np.random.Generator) -> np.ndarray:
    """Constant velocity along one axis over the sequence's time: the route's mean speed (under Sim(3) any
    constant speed is the same estimate). The true speed profile would be information about the route."""
    along = route.gt[:, 0] - route.gt[0, 0]
    return np.column_stack([along, np.zeros_like(along), np.zeros_like(along)])


# name -> positions of the null estimate on the ground truth's time stamps (chosen by table)
GENERATORS: dict[NullEstimate, Callable[[Route, np.random.Generator], np.ndarray]] = {
    NullEstimate.SHUFFLED_STEPS: _shuffled_steps,
    NullEstimate.RANDOM_WALK: _random_walk,
    NullEstimate.STRAIGHT_LINE: _straight_line,
}
RANDOM: tuple[NullEstimate, ...] = (NullEstimate.SHUFFLED_STEPS, NullEstimate.RANDOM_WALK)
DETERMINISTIC: tuple[NullEstimate, ...] = (NullEstimate.STRAIGHT_LINE,)


def _with_scale(alignment: Alignment) -> bool | None:
    return {Alignment.SIM3: True, Alignment.SE3: False}.get(alignment)


def estimate_ratio(gt: np.ndarray, est_stamps: np.ndarray, est_positions: np.ndarray,
                   convention: EvaluationConvention = DEFAULT_CONVENTION) -> float:
    """APE ratio of an estimate given by positions, evaluated like a run (evo association and alignment)."""
    gt_ids, est_ids = matching_time_indices(gt[:, 0], est_stamps, convention.max_diff)
    ref, est = gt[gt_ids, 1:4], est_positions[est_ids]
    scale = _with_scale(convention.alignment)
    if scale is not None:  # evo's equations; its rank check would refuse the (collinear) straight line
        rotation, translation, s = umeyama_alignment(est.T, ref.T, scale, check_rank=False)
        est = (s * (rotation @ est.T)).T + translation
    elif convention.alignment is Alignment.ORIGIN:
        est = est - est[0] + ref[0]  # positions only: the null estimates carry no meaningful first orientation
    ape = float(np.sqrt(np.mean(np.sum((est - ref) ** 2, axis=1))))
    noinfo = float(np.sqrt(np.mean(np.sum((ref - ref.mean(axis=0)) ** 2, axis=1))))
    return ape / noinfo if noinfo > 0 else float("nan")


@dataclass(frozen=True)
class NullModel:
    """The null of one ground-truth span: each random family's draws (APE ratios) and each deterministic
    estimate's ratio. A run must beat every family, so each question asks the most lenient one."""

    sequence: str
    fingerprint: str
    n_poses: int
    t_first: float
    t_last: float
    seed: int
    draws: dict[str, tuple[float, ...]]
    trivial: dict[str, float] = field(default_factory=dict)

    def _finite(self, family: str) -> np.ndarray:
        values = np.asarray(self.draws[family], dtype=float)
        return values[np.isfinite(values)]

    def quantile(self, q: float) -> float:
        """The lowest of the families' ``q``-quantiles."""
        values = [float(np.quantile(d, q)) for d in map(self._finite, self.draws) if len(d)]
        return min(values) if values else float("nan")

    @property
    def trivial_min(self) -> float:
        values = [v for v in self.trivial.values() if np.isfinite(v)]
        return float(min(values)) if values else float("nan")

    def share_at_or_below(self, ratio: float) -> float:
        """The highest share, over the random families, of draws scoring ``ratio`` or better: how often an
        estimate without information about the route does as well."""
        shares = [float(np.mean(d <= ratio)) for d in map(self._finite, self.draws) if len(d)]
        return max(shares) if shares and np.isfinite(ratio) else float("nan")

    @property
    def n_draws(self) -> int:
        return min(len(d) for d in self.draws.values()) if self.draws else 0

    def summary(self) -> dict[str, float]:
        out = {f"q{round(q * 100):02d}": self.quantile(q) for q in REPORTED_QUANTILES}
        for family in self.draws:
            out.update({f"{family}_q{round(q * 100):02d}": float(np.quantile(self._finite(family), q))
                        for q in (0.01, 0.5)})
        return {**out, **{name: float(v) for name, v in self.trivial.items()}, "draws": self.n_draws}


def code_version() -> str:
    return source_code_version(Path(__file__).resolve().parents[2], ("analysis/core/null_model.py",
                               "analysis/core/pose_arrays.py"), "null")


def compute_null(sequence: str, gt: np.ndarray, convention: EvaluationConvention = DEFAULT_CONVENTION,
                 n_draws: int = DEFAULT_DRAWS, seed: int = DEFAULT_SEED) -> NullModel:
    """The null of ``gt`` (``(n, 8)`` TUM rows): ``n_draws`` seeded draws of each random family and the
    deterministic estimates."""
    gt = np.asarray(gt, dtype=float)
    rng, route, stamps = np.random.default_rng(seed), Route.of(gt), gt[:, 0]
    draws = {name.value: tuple(estimate_ratio(gt, stamps, GENERATORS[name](route, rng), convention)
                               for _ in range(n_draws)) for name in RANDOM}
    trivial = {name.value: estimate_ratio(gt, stamps, GENERATORS[name](route, rng), convention)
               for name in DETERMINISTIC}
    return NullModel(sequence, sha256_bytes(np.ascontiguousarray(gt).tobytes()), len(gt), float(stamps[0]),
                     float(stamps[-1]), seed, draws, trivial)


def null_cache_dir() -> Path:
    return cache_dir() / "null_models"


def _deciding_convention(convention: EvaluationConvention, gt: np.ndarray) -> dict[str, Any]:
    """The convention's values a null depends on. Its estimates are stamped with the ground truth's own times,
    so when those are strictly increasing every tolerance pairs each stamp with itself: the tolerance is then
    left out, and the audit's sensitivity grid (one evaluation per tolerance) reuses the nulls."""
    if len(gt) > 1 and bool(np.all(np.diff(gt[:, 0]) > 0)):
        return convention.without_tolerance()
    return convention.as_dict()


def null_model(sequence: str, gt: np.ndarray, convention: EvaluationConvention | Mapping | None = None, *,
               n_draws: int = DEFAULT_DRAWS, seed: int = DEFAULT_SEED, cache: bool = True,
               cache_root: str | Path | None = None) -> NullModel:
    """``compute_null``, reused from the record cache when the same rows, convention, draws, seed and code match."""
    convention = convention_from(convention)
    gt = np.asarray(gt, dtype=float)
    digest = sha256_bytes(np.ascontiguousarray(gt).tobytes())
    key = record_cache.content_key({"gt": digest, "convention": _deciding_convention(convention, gt),
                                    "draws": n_draws, "seed": seed, "code": code_version()})
    path = record_cache.record_file(Path(cache_root) if cache_root else null_cache_dir(), f"{sequence}", key)
    cached = record_cache.read_record(path, key, NULL_SCHEMA) if cache else None
    if cached is not None:
        model = cached["model"]
        return NullModel(**{**model, "draws": {k: tuple(v) for k, v in model["draws"].items()}})
    model = compute_null(sequence, gt, convention, n_draws, seed)
    if cache:
        record_cache.write_record(path, {"schema": NULL_SCHEMA, "key": key, "model": asdict(model)})
    return model


def span_rows(gt: np.ndarray, t_first: float, t_last: float) -> tuple[int, int] | None:
    """The ground-truth rows ``[i0, i1)`` a run's associated span covers, widened to the quantisation grid."""
    n = len(gt)
    if not (np.isfinite(t_first) and np.isfinite(t_last)) or n < MIN_NULL_POSES:
        return None
    step = max(1, n // SPAN_STEPS)
    i0 = int(np.searchsorted(gt[:, 0], t_first, side="left"))
    i1 = int(np.searchsorted(gt[:, 0], t_last, side="right"))
    i0, i1 = (i0 // step) * step, min(n, -(-i1 // step) * step)
    return (i0, i1) if i1 - i0 >= MIN_NULL_POSES else None


def attach_nulls(table: pd.DataFrame, gt_arrays: Mapping[str, np.ndarray],
                 convention: EvaluationConvention | Mapping | None = None, *, n_draws: int = DEFAULT_DRAWS,
                 seed: int = DEFAULT_SEED, cache: bool = True, cache_root: str | Path | None = None) -> pd.DataFrame:
    """A copy of a run table with ``NULL_COLUMNS``: each evaluated run's null, from its sequence's ground truth
    cropped to the run's associated span (``t_first``..``t_last``). Rows without a ratio keep them missing."""
    out = table.copy()
    for name in NULL_COLUMNS:
        out[name] = np.nan
    if out.empty or "ape_ratio" not in out:
        return out
    spans: dict[object, tuple[str, int, int]] = {}
    for index, row in out.iterrows():
        gt = gt_arrays.get(str(row["sequence"]))
        if gt is None or not np.isfinite(row["ape_ratio"]):
            continue
        span = span_rows(gt, float(row["t_first"]), float(row["t_last"]))
        if span is not None:
            spans[index] = (str(row["sequence"]), *span)
    models = _models(sorted(set(spans.values())), gt_arrays, convention, n_draws, seed, cache, cache_root)
    for index, key in spans.items():
        model = models[key]
        out.loc[index, list(NULL_COLUMNS)] = [model.quantile(0.01), model.quantile(0.05), model.quantile(0.5),
                                              model.trivial_min, model.share_at_or_below(float(out.at[index, "ape_ratio"])),
                                              model.n_draws]
    return out


def _one_model(key: tuple[str, int, int], gt: np.ndarray, convention, n_draws: int, seed: int, cache: bool,
               cache_root) -> tuple[tuple[str, int, int], NullModel]:
    return key, null_model(key[0], gt, convention, n_draws=n_draws, seed=seed, cache=cache, cache_root=cache_root)


def _models(keys: list[tuple[str, int, int]], gt_arrays: Mapping[str, np.ndarray], convention, n_draws: int,
            seed: int, cache: bool, cache_root) -> dict[tuple[str, int, int], NullModel]:
    """The null of every (sequence, span): each is seconds of single-threaded draws on a KITTI route and they
    are independent, so a cold archive table computes them two at a time (cached ones are only read)."""
    jobs = [(key, gt_arrays[key[0]][key[1]:key[2]]) for key in keys]
    if len(jobs) < 2:
        return dict(_one_model(key, gt, convention, n_draws, seed, cache, cache_root) for key, gt in jobs)
    from concurrent.futures import as_completed

    from runners.worker_pool import inheriting_context, worker_pool
    with worker_pool(min(NULL_WORKERS, len(jobs)), mp_context=inheriting_context()) as pool:
        futures = [pool.submit(_one_model, key, gt, convention, n_draws, seed, cache, cache_root) for key, gt in jobs]
        return dict(future.result() for future in as_completed(futures))


def null_models(gt_arrays: Mapping[str, np.ndarray], convention: EvaluationConvention | Mapping | None = None,
                **kwargs) -> dict[str, NullModel]:
    """Each sequence's null over its whole ground truth (what the figures and the null table show)."""
    return {seq: null_model(seq, gt, convention, **kwargs) for seq, gt in gt_arrays.items()
            if gt is not None and len(gt) >= MIN_NULL_POSES}


def null_quantile_table(gt_arrays: Mapping[str, np.ndarray], convention: EvaluationConvention | Mapping | None = None,
                        **kwargs) -> pd.DataFrame:
    """One row per sequence: its whole ground truth's null quantiles and deterministic estimates' ratios."""
    return pd.DataFrame([{"sequence": seq, "poses": model.n_poses, **model.summary()}
                         for seq, model in null_models(gt_arrays, convention, **kwargs).items()])
