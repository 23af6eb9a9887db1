"""Can a tracker tell when to distrust itself? Its health signals tested against its measured error (issue 26).

Input: one row per frame of every live run (``analysis.live.trust_frames``), with the run's sequence, tracker
(``method``) and branch. Two events are predicted, each frame at a time:

* ``worst``: the frame's local error (``trust_frames.local_errors``) is above the 90th percentile of that
  tracker's local errors on its *clean* runs of the same sequence (``error_thresholds``); missing where the local
  error is, and for a (sequence, tracker) without a clean frame with a local error;
* ``lost_within``: the tracker stops returning poses within the next k frames.

Every signal is turned into a risk score by its direction in ``runners.trackers.health`` (a signal whose larger
value means health: risk = minus the signal). Two derived signals (``DERIVED``): ``state_ok`` (the tracker's own
state is OK) and ``combined``, the mean over the signals the tracker writes of their z-scores against its clean
frames of the same sequence (documented in docs/trust_signals.md). The score of a signal is its AUROC:
P(risk of an event frame > risk of a non-event frame) + half the ties -- 1 flags the events perfectly, 0.5 is
chance, 0 is perfectly backwards. Intervals resample *runs* (with replacement, within each sequence x tracker x
branch cell; ``n_boot`` multinomial draws, one ``numpy.random.Generator``, cells in sorted order): frames of a
run are not independent, runs are. A cell without an event frame or without a non-event frame has no AUROC
(missing, never 0.5).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.live.bootstrap import MIN_UNITS_FOR_INTERVAL
from runners.trackers.health import COLUMNS, SIGNALS, SIGNALS_BY_TRACKER, Direction
from runners.vocabulary import Branch

WORST_QUANTILE = 0.9
EVENTS: dict[str, str] = {"worst": "worst 10 % of frames (local error)", "lost_within": "frames before a loss"}
CORRUPTED = "corrupted"          # the branch label of every corrupted branch pooled
RUN_KEYS: tuple[str, ...] = ("sequence", "method", "branch", "run_id")
DERIVED: dict[str, str] = {"state_ok": "state OK", "combined": "combined (mean z-score)"}
TRACKER_NAMES: dict[str, str] = {"orbslam3": "ORB-SLAM3", "sparse_vo": "sparse_vo", "flow_vo": "flow_vo"}


def signal_label(signal: str) -> str:
    return DERIVED.get(signal) or COLUMNS[signal].label


def signals_of(method: str) -> tuple[str, ...]:
    """The signals analysed for a tracker: its own (``health.SIGNALS_BY_TRACKER``), then the derived ones."""
    return tuple(s for s in SIGNALS if s in SIGNALS_BY_TRACKER.get(method, SIGNALS)) + tuple(DERIVED)


def error_thresholds(frames: pd.DataFrame, quantile: float = WORST_QUANTILE) -> pd.Series:
    """Per (sequence, method): the ``quantile`` of the local error over the tracker's clean frames."""
    clean = frames[frames["branch"] == Branch.CLEAN.value]
    return clean.groupby(["sequence", "method"])["local_error"].quantile(quantile).rename("threshold")


def _clean_moments(frames: pd.DataFrame, signal: str) -> pd.DataFrame:
    clean = frames[frames["branch"] == Branch.CLEAN.value]
    return clean.groupby(["sequence", "method"])[signal].agg(["mean", "std"])


def add_events_and_derived(frames: pd.DataFrame, quantile: float = WORST_QUANTILE) -> pd.DataFrame:
    """``worst`` (1/0/NaN), ``threshold``, ``state_ok`` and ``combined`` added to the frame table."""
    out = frames.copy()
    out = out.join(error_thresholds(out, quantile), on=["sequence", "method"])
    error = out["local_error"].to_numpy(float)
    out["worst"] = np.where(np.isfinite(error) & np.isfinite(out["threshold"].to_numpy(float)),
                            (error > out["threshold"].to_numpy(float)).astype(float), np.nan)
    out["state_ok"] = out["healthy"].astype(float)
    z, counts = [], []
    for signal in SIGNALS:
        moments = _clean_moments(out, signal)
        joined = out[["sequence", "method"]].join(moments, on=["sequence", "method"])
        written = out["method"].map(lambda m, s=signal: s in SIGNALS_BY_TRACKER.get(m, SIGNALS)).to_numpy(bool)
        std = joined["std"].to_numpy(float)
        used = written & (std > 0)  # a signal constant over the clean frames cannot rank anything: left out
        with np.errstate(invalid="ignore", divide="ignore"):
            score = (out[signal].to_numpy(float) - joined["mean"].to_numpy(float)) / np.where(std > 0, std, np.nan)
        z.append(np.where(used, score, 0.0))
        counts.append(used.astype(float))
    # the mean over the signals the tracker writes (with a clean spread); missing when any of them is missing on
    # the frame (an old record without the ratio columns gets no combined value made of fewer signals)
    with np.errstate(invalid="ignore", divide="ignore"):
        out["combined"] = np.sum(z, axis=0) / np.sum(counts, axis=0)
    floor = out[out["branch"] == Branch.CLEAN.value].groupby(["sequence", "method"])["combined"].quantile(
        1 - quantile).rename("combined_floor")
    out = out.join(floor, on=["sequence", "method"])
    # healthy by its signals too: the state is OK and the combined signal is not in its clean bottom decile
    out["signals_healthy"] = out["healthy"].astype(bool) & (out["combined"] >= out["combined_floor"]).fillna(False)
    return out


def risk_of(frames: pd.DataFrame, signal: str) -> np.ndarray:
    """The risk score of a signal: minus the signal for a higher-is-healthier one (the derived ones are too)."""
    values = frames[signal].to_numpy(float)
    direction = COLUMNS[signal].direction if signal in COLUMNS else Direction.HIGHER_IS_HEALTHIER
    return -values if direction is Direction.HIGHER_IS_HEALTHIER else values


def weighted_auroc(risk: np.ndarray, label: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """AUROC of ``risk`` for ``label`` (1 event, 0 not), for each row of ``weights`` (frame multiplicities of
    bootstrap replicates; None: one replicate, all 1). Ties count one half. NaN without both classes."""
    risk, label = np.asarray(risk, float), np.asarray(label, float)
    w = np.ones((1, len(risk))) if weights is None else np.atleast_2d(np.asarray(weights, float))
    if len(risk) == 0:
        return np.full(len(w), np.nan)
    order = np.argsort(risk, kind="stable")
    values, starts = np.unique(risk[order], return_index=True)
    positive = (label[order] == 1)[None, :]
    w = w[:, order]
    pos = np.add.reduceat(w * positive, starts, axis=1)
    neg = np.add.reduceat(w * ~positive, starts, axis=1)
    below = np.cumsum(neg, axis=1) - neg
    denominator = pos.sum(axis=1) * neg.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denominator > 0, (pos * (below + 0.5 * neg)).sum(axis=1) / denominator, np.nan)


@dataclass(frozen=True)
class BootstrapSpec:
    n_boot: int = 1000
    rng_seed: int = 0
    ci: float = 0.95


def _cells(frames: pd.DataFrame):
    """(sequence, method, branch) cells, each corrupted branch and all of them pooled (``CORRUPTED``)."""
    corrupted = frames[frames["branch"] != Branch.CLEAN.value].assign(branch=CORRUPTED)
    pooled = pd.concat([frames, corrupted], ignore_index=True)
    return sorted(pooled.groupby(["sequence", "method", "branch"]), key=lambda item: item[0])


def _score(cell: pd.DataFrame, event: str, signal: str, draws: np.ndarray, ci: float) -> dict:
    risk, label = risk_of(cell, signal), cell[event].to_numpy(float)
    keep = np.isfinite(risk) & np.isfinite(label)
    run_index = pd.factorize(cell["run_id"])[0][keep]
    point = weighted_auroc(risk[keep], label[keep])[0]
    replicates = weighted_auroc(risk[keep], label[keep], draws[:, run_index]) if keep.any() else np.array([np.nan])
    n_runs = int(cell.loc[keep, "run_id"].nunique())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # One run resampled is that run every time: no interval rather than a zero-width one.
        low, high = np.nanquantile(replicates, [(1 - ci) / 2, (1 + ci) / 2]) \
            if np.isfinite(point) and n_runs >= MIN_UNITS_FOR_INTERVAL else (np.nan, np.nan)
    return {"n_runs": n_runs, "n_frames": int(keep.sum()),
            "n_events": int(label[keep].sum()), "auroc": point, "low": low, "high": high}


def auroc_table(frames: pd.DataFrame, spec: BootstrapSpec = BootstrapSpec()) -> pd.DataFrame:
    """AUROC with a run-bootstrap interval per sequence x tracker x branch x event x signal."""
    rng = np.random.default_rng(spec.rng_seed)
    rows = []
    for (sequence, method, branch), cell in _cells(frames):
        n_runs = cell["run_id"].nunique()
        draws = rng.multinomial(n_runs, np.full(n_runs, 1.0 / n_runs), size=spec.n_boot)
        for event in EVENTS:
            for signal in signals_of(method):
                rows.append({"sequence": sequence, "method": method, "branch": branch, "event": event,
                             "signal": signal, **_score(cell, event, signal, draws, spec.ci)})
    return pd.DataFrame(rows, columns=["sequence", "method", "branch", "event", "signal", "n_runs", "n_frames",
                                       "n_events", "auroc", "low", "high"])


def reliability(frames: pd.DataFrame, n_bins: int = 5,
                quantiles: tuple[float, ...] = (0.5, 0.9)) -> pd.DataFrame:
    """Error quantiles per signal bin: per sequence x tracker x signal, the frames with a local error binned by
    the signal's quantiles (``n_bins``; fewer where values repeat), then each bin's error quantiles."""
    rows = []
    for (sequence, method), group in frames.groupby(["sequence", "method"], sort=True):
        for signal in [s for s in signals_of(method) if s != "state_ok"]:  # a 0/1 state has no quantile bins
            data = group[[signal, "local_error", "worst"]].dropna(subset=[signal, "local_error"])
            if data[signal].nunique() < 2:
                continue
            bins = pd.qcut(data[signal].rank(method="first"), n_bins, labels=False, duplicates="drop")
            for number, part in data.groupby(bins):
                errors = part["local_error"].to_numpy(float)
                rows.append({"sequence": sequence, "method": method, "signal": signal, "bin": int(number),
                             "signal_low": part[signal].min(), "signal_high": part[signal].max(),
                             "signal_median": part[signal].median(), "n_frames": len(part),
                             "share_worst": part["worst"].mean(),
                             **{f"error_q{int(q * 100)}": float(np.quantile(errors, q)) for q in quantiles}})
    return pd.DataFrame(rows)


def silent_drift(frames: pd.DataFrame) -> pd.DataFrame:
    """Per sequence x tracker x branch: frames in the worst decile, how many of them the tracker called OK
    (``n_silent``), and how many it called OK while its combined signal was also above its clean bottom decile
    (``n_silent_signals``: silent even by its own signals)."""
    data = frames[frames["worst"].notna()]
    keys = ["sequence", "method", "branch"]
    worst = data[data["worst"] == 1]
    table = data.groupby(keys).size().rename("n_frames").to_frame()
    table["n_worst"] = worst.groupby(keys).size()
    table["n_silent"] = worst[worst["healthy"]].groupby(keys).size()
    table["n_silent_signals"] = worst[worst["signals_healthy"]].groupby(keys).size()
    counts = {"n_worst": 0, "n_silent": 0, "n_silent_signals": 0}
    table = table.fillna(counts).astype(dict.fromkeys(counts, int)).reset_index()
    with np.errstate(invalid="ignore", divide="ignore"):
        table["share_silent"] = table["n_silent"] / table["n_worst"].where(table["n_worst"] > 0)
    return table


def silent_per_tracker(silent: pd.DataFrame) -> pd.DataFrame:
    """Silent-drift counts per sequence x tracker over the corrupted branches (clean frames left out)."""
    corrupted = silent[silent["branch"] != Branch.CLEAN.value]
    table = corrupted.groupby(["sequence", "method"])[["n_frames", "n_worst", "n_silent", "n_silent_signals"]]\
        .sum().reset_index()
    table["share_silent"] = table["n_silent"] / table["n_worst"].where(table["n_worst"] > 0)
    return table
