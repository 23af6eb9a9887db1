"""Bootstrap confidence intervals across seeds for paired dAPE, win counts and Spearman rho.

The unit of resampling is the seed *within one grid cell* (branch, condition, severity, sequence):
a seed fixes the corrupted input (and the tracker's randomness), so both trackers' runs of one seed
are resampled together and the pairing of the paper's dAPE is kept. For a cell with seeds ``S`` a
replicate draws ``|S|`` seeds with replacement; each method's value is the mean of its conditional
metric over the drawn seeds whose run is valid (NaN when none is: the cell is then unpaired in that
replicate, never imputed). Statistics (dAPE per cell, win counts per branch, rho per family pair)
are recomputed on every replicate and summarised by percentile intervals. Everything is
deterministic given ``rng_seed`` (one ``numpy.random.Generator``, cells visited in sorted order).

A cell with fewer than ``MIN_UNITS_FOR_INTERVAL`` distinct seeds has no interval: resampling one seed returns it
every time, and a zero-width interval would read as certainty where nothing was measured. Its replicates are
NaN (its point estimate stays), and a branch's win counts have an interval only when every cell has one.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

CELL_KEYS: tuple[str, ...] = ("branch", "condition", "severity", "sequence")
REQUIRED: tuple[str, ...] = CELL_KEYS + ("method", "seed", "valid")
MIN_UNITS_FOR_INTERVAL = 2  # resampled units (seeds here, runs in analysis.live.trust) an interval needs


@dataclass(frozen=True)
class CellReplicates:
    """Point estimates and bootstrap replicates of per-method seed means for every grid cell."""

    cells: pd.DataFrame          # one row per cell: CELL_KEYS + n_seeds
    methods: tuple[str, ...]
    point: np.ndarray            # (n_cells, n_methods) mean over valid seeds (NaN: no valid seed)
    n_valid: np.ndarray          # (n_cells, n_methods) valid seeds per method
    replicates: np.ndarray       # (n_boot, n_cells, n_methods)
    ci: float

    def column(self, method: str) -> int:
        return self.methods.index(method)

    @property
    def resampled(self) -> np.ndarray:
        """Per cell: whether it has the distinct seeds an interval needs (its replicates are NaN otherwise)."""
        return (self.cells["n_seeds"] >= MIN_UNITS_FOR_INTERVAL).to_numpy(dtype=bool)


def _check(table: pd.DataFrame, metric: str) -> None:
    missing = [c for c in (*REQUIRED, metric) if c not in table.columns]
    if missing:
        raise ValueError(f"bootstrap: run table lacks column(s) {missing}; has {list(table.columns)}")


def _interval(samples: np.ndarray, ci: float, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    alpha = (1.0 - ci) / 2.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        low = np.nanquantile(samples, alpha, axis=axis)
        high = np.nanquantile(samples, 1.0 - alpha, axis=axis)
    return low, high


def resample_cells(table: pd.DataFrame, methods: tuple[str, ...], *, metric: str = "ape_rmse",
                   n_boot: int = 2000, rng_seed: int = 0, ci: float = 0.95) -> CellReplicates:
    """Bootstrap the per-method seed means of ``metric`` in every cell where any of ``methods`` ran."""
    _check(table, metric)
    if n_boot < 1 or not 0 < ci < 1:
        raise ValueError(f"bootstrap: need n_boot >= 1 and 0 < ci < 1, got n_boot={n_boot}, ci={ci}")
    methods = tuple(str(m) for m in methods)
    rows = table[table["method"].astype(str).isin(methods)].copy()
    rows["severity"] = rows["severity"].astype("Int64")
    rows["sequence"] = rows["sequence"].astype(str)
    valid = rows["valid"].astype("boolean").fillna(False).astype(bool) & rows[metric].notna()
    rows["_value"] = np.where(valid, rows[metric].astype(float), np.nan)
    duplicated = rows.duplicated([*CELL_KEYS, "method", "seed"])
    if duplicated.any():
        raise ValueError("bootstrap: several rows for one (cell, method, seed): "
                         f"{rows[duplicated][[*CELL_KEYS, 'method', 'seed']].head().to_dict('records')}")
    rng = np.random.default_rng(rng_seed)
    cell_rows, points, counts, replicates = [], [], [], []
    for key, cell in rows.groupby(list(CELL_KEYS), sort=True, dropna=False):
        wide = cell.pivot(index="seed", columns="method", values="_value").reindex(columns=list(methods))
        values = wide.to_numpy(dtype=float)                          # (n_seeds, n_methods)
        draws = rng.integers(0, len(values), size=(n_boot, len(values)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            resampled = np.nanmean(values[draws], axis=1)             # (n_boot, n_methods)
            replicates.append(resampled if len(values) >= MIN_UNITS_FOR_INTERVAL else np.full_like(resampled, np.nan))
            points.append(np.nanmean(values, axis=0))
        counts.append(np.sum(~np.isnan(values), axis=0))
        cell_rows.append({**dict(zip(CELL_KEYS, key)), "n_seeds": len(values)})
    cells = pd.DataFrame(cell_rows, columns=[*CELL_KEYS, "n_seeds"])
    n_methods = len(methods)
    return CellReplicates(
        cells=cells, methods=methods,
        point=np.array(points).reshape(-1, n_methods), n_valid=np.array(counts).reshape(-1, n_methods),
        replicates=np.stack(replicates, axis=1) if replicates else np.empty((n_boot, 0, n_methods)), ci=ci)


def delta_intervals(boot: CellReplicates, method_a: str, method_b: str) -> pd.DataFrame:
    """dAPE = a - b per paired cell (both have a valid seed), with percentile CI; > 0 favours ``b``.

    ``share_b_better`` is the share of replicates (where the cell stays paired) with dAPE > 0.
    """
    a, b = boot.column(method_a), boot.column(method_b)
    point = boot.point[:, a] - boot.point[:, b]
    samples = boot.replicates[:, :, a] - boot.replicates[:, :, b]
    low, high = _interval(samples, boot.ci)
    paired_reps = ~np.isnan(samples)
    with np.errstate(invalid="ignore", divide="ignore"):
        share_b = np.sum(samples > 0, axis=0) / paired_reps.sum(axis=0)
    out = boot.cells.assign(
        method_a=method_a, method_b=method_b, value_a=boot.point[:, a], value_b=boot.point[:, b],
        n_valid_a=boot.n_valid[:, a], n_valid_b=boot.n_valid[:, b], delta=point,
        delta_ci_low=low, delta_ci_high=high, share_b_better=share_b)
    return out[~np.isnan(point)].reset_index(drop=True)


def _wins(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    paired = ~np.isnan(samples)
    return paired.sum(axis=-1), (samples < 0).sum(axis=-1), (samples > 0).sum(axis=-1), (samples == 0).sum(axis=-1)


def win_count_intervals(boot: CellReplicates, method_a: str, method_b: str) -> pd.DataFrame:
    """Per branch: paired cells and wins of ``a`` (dAPE < 0) and ``b`` (dAPE > 0), with percentile CIs."""
    a, b = boot.column(method_a), boot.column(method_b)
    point = boot.point[:, a] - boot.point[:, b]
    samples = boot.replicates[:, :, a] - boot.replicates[:, :, b]
    rows = []
    for branch in pd.unique(boot.cells["branch"]):
        mask = (boot.cells["branch"] == branch).to_numpy()
        n_pair, wins_a, wins_b, ties = _wins(point[mask])
        rep_pair, rep_a, rep_b, _ = _wins(samples[:, mask])
        resampled = bool(boot.resampled[mask].all())
        row = {"branch": branch, "method_a": method_a, "method_b": method_b, "n_paired": int(n_pair),
               "wins_a": int(wins_a), "wins_b": int(wins_b), "ties": int(ties)}
        for name, reps in (("n_paired", rep_pair), ("wins_a", rep_a), ("wins_b", rep_b)):
            low, high = _interval(reps.astype(float), boot.ci) if resampled else (np.nan, np.nan)
            row[f"{name}_ci_low"], row[f"{name}_ci_high"] = float(low), float(high)
        rows.append(row)
    return pd.DataFrame(rows)


def _rho(x: np.ndarray, y: np.ndarray, min_points: int) -> float:
    common = ~np.isnan(x) & ~np.isnan(y)
    if common.sum() < min_points or np.ptp(x[common]) == 0 or np.ptp(y[common]) == 0:
        return np.nan
    return float(spearmanr(x[common], y[common]).statistic)


def rho_intervals(boot: CellReplicates, pairs: dict[str, str], *, geometry_branch: str = "geometry_aware",
                  compound_branch: str = "compound", min_points: int = 3) -> pd.DataFrame:
    """Spearman rho between each geometry-aware severity curve and its compound one, per method, with CI.

    Curves are the per-severity seed means of one sequence; severities valid in both curves enter
    (fewer than ``min_points`` or a constant curve gives NaN). ``share_nan`` is the share of replicates
    in which rho was undefined; the interval is over the defined ones.
    """
    rows = []
    cells = boot.cells
    for sequence in sorted(cells["sequence"].unique()):
        for method in boot.methods:
            m = boot.column(method)
            for geometry, compound in pairs.items():
                sel_g = ((cells["branch"] == geometry_branch) & (cells["condition"] == geometry)
                         & (cells["sequence"] == sequence)).to_numpy()
                sel_c = ((cells["branch"] == compound_branch) & (cells["condition"] == compound)
                         & (cells["sequence"] == sequence)).to_numpy()
                severities = sorted(set(cells.loc[sel_g, "severity"]) & set(cells.loc[sel_c, "severity"]))
                if not severities:
                    continue
                idx_g = [np.flatnonzero(sel_g & (cells["severity"] == s).to_numpy())[0] for s in severities]
                idx_c = [np.flatnonzero(sel_c & (cells["severity"] == s).to_numpy())[0] for s in severities]
                point = _rho(boot.point[idx_g, m], boot.point[idx_c, m], min_points)
                reps = np.array([_rho(boot.replicates[r, idx_g, m], boot.replicates[r, idx_c, m], min_points)
                                 for r in range(boot.replicates.shape[0])])
                if not boot.resampled[idx_g + idx_c].all():
                    reps = np.full_like(reps, np.nan)  # a curve point without an interval: none for the curve
                low, high = _interval(reps, boot.ci)
                n_common = int(np.sum(~np.isnan(boot.point[idx_g, m]) & ~np.isnan(boot.point[idx_c, m])))
                rows.append({"sequence": sequence, "method": method, "geometry_condition": geometry,
                             "compound_condition": compound, "n_severities": n_common, "rho": point,
                             "rho_ci_low": float(low), "rho_ci_high": float(high),
                             "share_nan": float(np.isnan(reps).mean())})
    return pd.DataFrame(rows, columns=["sequence", "method", "geometry_condition", "compound_condition",
                                       "n_severities", "rho", "rho_ci_low", "rho_ci_high", "share_nan"])


def seed_aggregated_table(table: pd.DataFrame, *, metric: str = "ape_rmse",
                          extra_metrics: tuple[str, ...] = ("rpe_rmse",)) -> pd.DataFrame:
    """One row per (cell, method): conditional metrics averaged over valid seeds, for the paper's functions.

    ``valid`` is True when at least one seed of the cell is valid; ``n_seeds`` / ``n_valid_seeds`` keep
    the denominators; ``status`` is "OK" for those rows and the most frequent seed status otherwise.
    Use the per-seed table for valid-run rates (every seed is an attempt) and this one for dAPE.
    """
    _check(table, metric)
    metrics = [metric] + [m for m in extra_metrics if m in table.columns]
    rows = table.copy()
    valid = rows["valid"].astype("boolean").fillna(False).astype(bool)
    for name in metrics:
        rows[name] = rows[name].where(valid)
    rows["_valid"] = valid
    keys = [*CELL_KEYS, "method"]
    rows["severity"] = rows["severity"].astype("Int64")
    grouped = rows.groupby(keys, sort=True, dropna=False)
    out = grouped[metrics].mean()
    out["n_seeds"] = grouped.size()
    out["n_valid_seeds"] = grouped["_valid"].sum().astype(int)
    out["valid"] = out["n_valid_seeds"] > 0
    out["status"] = grouped["status"].agg(lambda s: s.mode().iloc[0]) if "status" in rows else "OK"
    out.loc[out["valid"], "status"] = "OK"
    return out.reset_index()
