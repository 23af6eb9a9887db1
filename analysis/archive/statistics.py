"""The paper's statistics as pure functions over the run table (one row per grid cell x method)."""
from __future__ import annotations

from enum import Enum

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from analysis.archive.archive_layout import Method
from runners.vocabulary import SYNTHETIC_BRANCHES, Branch


class Denominator(str, Enum):
    """Which runs count as attempts in a valid-run rate."""

    ARCHIVED_ATTEMPTS = "archived_attempts"   # the paper's: runs whose output was archived
    INCLUDING_CRASHES = "including_crashes"   # also runs that crashed or were killed


# A run with a verdict on the tracker (valid True/False); MISSING, MALFORMED, INPUT_MISSING and
# CHECKSUM_MISMATCH carry none (valid is NA) and are never attempts.
CRASH_STATUSES: frozenset[str] = frozenset({"CRASH", "KILLED"})
PAIRED_BRANCHES: tuple[Branch, ...] = SYNTHETIC_BRANCHES + (Branch.REAL,)
LEARNED: tuple[Method, Method] = (Method.DPVO, Method.DROID)

# Geometry-aware family -> its compound counterpart (Spearman rho between severity curves).
GEOMETRY_TO_COMPOUND: dict[str, str] = {
    "low_light": "brightness+contrast",
    "rain": "rain+contrast",
    "fog": "fog+contrast",
}
# Synthetic condition -> its matched 4Seasons condition.
SYNTHETIC_TO_REAL: dict[str, str] = {
    "rain+contrast": "rainy",
    "fog+contrast": "winter",
    "brightness+contrast": "evening",
    "clean": "reference",
}
# The proxy ladder of Figure 3a: image-space -> geometry-aware -> compound -> real, per real condition.
# The image-space rung is the image-space component of the compound (contrast for rain/fog,
# brightness for evening); the paper does not name it, so this is a documented choice.
PROXY_LADDER: dict[str, dict[Branch, str]] = {
    "rainy": {Branch.IMAGE_SPACE: "contrast", Branch.GEOMETRY_AWARE: "rain",
              Branch.COMPOUND: "rain+contrast", Branch.REAL: "rainy"},
    "winter": {Branch.IMAGE_SPACE: "contrast", Branch.GEOMETRY_AWARE: "fog",
               Branch.COMPOUND: "fog+contrast", Branch.REAL: "winter"},
    "evening": {Branch.IMAGE_SPACE: "brightness", Branch.GEOMETRY_AWARE: "low_light",
                Branch.COMPOUND: "brightness+contrast", Branch.REAL: "evening"},
}
REQUIRED_COLUMNS: tuple[str, ...] = ("branch", "method", "sequence", "condition", "severity", "status", "valid")


def _check(table: pd.DataFrame, metric: str | None = None) -> None:
    needed = list(REQUIRED_COLUMNS) + ([metric] if metric else [])
    missing = [c for c in needed if c not in table.columns]
    if missing:
        raise ValueError(f"run table lacks column(s) {missing}; has {list(table.columns)}")


def _valid(table: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Rows with an evaluable trajectory and a metric value (conditional metrics)."""
    mask = table["valid"].astype("boolean").fillna(False).astype(bool) & table[metric].notna()
    return table[mask]


def attempt_mask(table: pd.DataFrame, denominator: Denominator = Denominator.ARCHIVED_ATTEMPTS) -> pd.Series:
    """Rows counted as attempts.

    ``archived_attempts`` (the paper's): a trajectory file is in the archive (``est_path`` set, possibly
    0 bytes) and the run has a verdict (``valid`` not NA). ``including_crashes`` adds runs that crashed or
    were killed without an archived trajectory. Never-run (MISSING) and no-verdict rows are never attempts.
    """
    has_verdict = table["valid"].astype("boolean").notna()
    archived = has_verdict & table["est_path"].notna() if "est_path" in table else has_verdict
    if Denominator(denominator) is Denominator.ARCHIVED_ATTEMPTS:
        return archived.astype(bool)
    return (archived | (has_verdict & table["status"].isin(CRASH_STATUSES))).astype(bool)


def valid_run_rate(table: pd.DataFrame, denominator: Denominator = Denominator.ARCHIVED_ATTEMPTS,
                   by: tuple[str, ...] = ("branch", "method")) -> pd.DataFrame:
    """Valid-run counts and rates with explicit denominators (see ``attempt_mask``); MISSING is never an attempt."""
    _check(table)
    mask = attempt_mask(table, denominator)
    attempts = table[mask]
    grouped = attempts.groupby(list(by), observed=True)
    out = pd.DataFrame({
        "n_valid": grouped["valid"].apply(lambda v: int(v.astype("boolean").fillna(False).sum())),
        "n_attempts": grouped.size(),
    })
    n_excluded = table[~mask].groupby(list(by), observed=True).size()
    out["n_excluded"] = n_excluded.reindex(out.index).fillna(0).astype(int)
    out["rate"] = out["n_valid"] / out["n_attempts"]
    out["denominator"] = Denominator(denominator).value
    return out.reset_index()


def status_counts(table: pd.DataFrame, by: tuple[str, ...] = ("branch", "method")) -> pd.DataFrame:
    """Rows per status (wide), for the denominators' audit trail."""
    _check(table)
    return (table.groupby(list(by) + ["status"], observed=True).size()
            .unstack("status", fill_value=0).reset_index())


def never_valid_conditions(table: pd.DataFrame, method: str, branch: str) -> list[str]:
    """Families with at least one attempt and no valid run at any recorded severity."""
    _check(table)
    rows = table[(table["method"] == method) & (table["branch"] == branch) & attempt_mask(table)]
    any_valid = rows.groupby("condition")["valid"].apply(lambda v: bool(v.astype("boolean").fillna(False).any()))
    return sorted(any_valid.index[~any_valid.to_numpy()].tolist())


def clean_medians(table: pd.DataFrame, metric: str = "ape_rmse") -> pd.DataFrame:
    """Median, worst value and its sequence of the conditional metric on clean KITTI, per method."""
    _check(table, metric)
    clean = _valid(table[table["branch"] == Branch.CLEAN.value], metric)
    rows = []
    for method, group in clean.groupby("method", observed=True):
        worst = group.loc[group[metric].idxmax()]
        rows.append({"method": method, "n": len(group), "median": float(group[metric].median()),
                     "max": float(worst[metric]), "max_sequence": worst["sequence"]})
    return pd.DataFrame(rows, columns=["method", "n", "median", "max", "max_sequence"])


def clean_per_sequence(table: pd.DataFrame, metric: str = "ape_rmse") -> pd.DataFrame:
    """Clean conditional metric, sequence x method (NaN where not valid)."""
    _check(table, metric)
    clean = _valid(table[table["branch"] == Branch.CLEAN.value], metric)
    return clean.pivot_table(index="sequence", columns="method", values=metric, aggfunc="first")


def paired_delta(table: pd.DataFrame, metric: str = "ape_rmse",
                 branches: tuple[Branch, ...] = PAIRED_BRANCHES + (Branch.CLEAN,)) -> pd.DataFrame:
    """dAPE = DPVO - DROID per (branch, condition, severity) where both learned methods are valid."""
    _check(table, metric)
    wanted = [Branch(b).value for b in branches]
    learned = _valid(table[table["branch"].isin(wanted) & table["method"].isin([m.value for m in LEARNED])], metric)
    keys = ["branch", "condition", "severity", "sequence"]
    keyed = learned.assign(severity=learned["severity"].astype("Int64"), sequence=learned["sequence"].astype(str))
    dpvo = keyed[keyed["method"] == Method.DPVO.value][keys + [metric]].rename(columns={metric: "ape_dpvo"})
    droid = keyed[keyed["method"] == Method.DROID.value][keys + [metric]].rename(columns={metric: "ape_droid"})
    for name, frame in (("DPVO", dpvo), ("DROID", droid)):
        duplicated = frame.duplicated(keys)
        if duplicated.any():
            raise ValueError(f"run table has several valid {name} rows for {frame[duplicated][keys].to_dict('records')}")
    wide = dpvo.merge(droid, on=keys, how="inner")
    wide["delta"] = wide["ape_dpvo"] - wide["ape_droid"]
    wide["winner"] = np.where(wide["delta"] < 0, Method.DPVO.value,
                              np.where(wide["delta"] > 0, Method.DROID.value, "tie"))
    order = {b.value: i for i, b in enumerate((Branch.CLEAN,) + PAIRED_BRANCHES)}
    wide = wide.sort_values(["branch", "condition", "severity"], key=lambda s: s.map(order) if s.name == "branch" else s)
    return wide[["branch", "condition", "severity", "sequence", "ape_dpvo", "ape_droid", "delta", "winner"]].reset_index(drop=True)


def win_counts(paired: pd.DataFrame) -> pd.DataFrame:
    """Per branch: paired settings, DPVO wins, DROID wins, ties (from ``paired_delta``)."""
    rows = []
    for branch, group in paired.groupby("branch", sort=False):
        rows.append({"branch": branch, "n_paired": len(group),
                     "dpvo_wins": int((group["winner"] == Method.DPVO.value).sum()),
                     "droid_wins": int((group["winner"] == Method.DROID.value).sum()),
                     "ties": int((group["winner"] == "tie").sum())})
    return pd.DataFrame(rows, columns=["branch", "n_paired", "dpvo_wins", "droid_wins", "ties"])


def reversals(paired: pd.DataFrame, branch: str, majority: str | None = None) -> pd.DataFrame:
    """Paired settings of a branch won by the method that wins fewer of that branch's settings."""
    rows = paired[paired["branch"] == branch]
    if rows.empty:
        return rows
    if majority is None:
        majority = rows["winner"].value_counts().idxmax()
    return rows[rows["winner"] != majority].reset_index(drop=True)


def conditions_always_won(paired: pd.DataFrame, branch: str, method: str) -> list[str]:
    """Families of a branch where ``method`` has lower APE at every paired severity."""
    rows = paired[paired["branch"] == branch]
    if rows.empty:  # no paired setting (e.g. every run of one method set aside): no family is always won
        return []
    always = rows.groupby("condition")["winner"].apply(lambda w: bool((w == method).all()))
    return sorted(always.index[always.to_numpy()].tolist())


def severity_curve(table: pd.DataFrame, method: str, condition: str, metric: str = "ape_rmse") -> pd.Series:
    """Conditional metric by severity for one method and family (valid runs only, severity-sorted)."""
    _check(table, metric)
    rows = _valid(table[(table["method"] == method) & (table["condition"] == condition)], metric)
    curve = rows.set_index(rows["severity"].astype("Int64"))[metric].sort_index()
    curve.index.name = "severity"
    return curve


def severity_correlations(table: pd.DataFrame, metric: str = "ape_rmse",
                          pairs: dict[str, str] | None = None,
                          methods: tuple[Method, ...] = LEARNED) -> pd.DataFrame:
    """Spearman rho between each geometry-aware severity curve and its compound counterpart, per method.

    Only severities valid in both curves enter; fewer than three common points gives rho = NaN.
    """
    pairs = GEOMETRY_TO_COMPOUND if pairs is None else pairs
    rows = []
    for method in methods:
        for geometry, compound in pairs.items():
            curve_g = severity_curve(table, Method(method).value, geometry, metric)
            curve_c = severity_curve(table, Method(method).value, compound, metric)
            common = curve_g.index.intersection(curve_c.index)
            rho = np.nan
            if len(common) >= 3:
                rho = float(spearmanr(curve_g.loc[common].to_numpy(), curve_c.loc[common].to_numpy()).statistic)
            rows.append({"method": Method(method).value, "geometry_condition": geometry,
                         "compound_condition": compound, "n_severities": len(common), "rho": rho})
    return pd.DataFrame(rows)


def mean_margin(paired: pd.DataFrame, branch: str, condition: str) -> dict[str, float | int]:
    """Mean dAPE of one family over its paired severities (NaN and n=0 when none is paired)."""
    rows = paired[(paired["branch"] == branch) & (paired["condition"] == condition)]
    return {"margin": float(rows["delta"].mean()) if len(rows) else np.nan, "n": len(rows)}


def transfer_margins(paired: pd.DataFrame, mapping: dict[str, str] | None = None) -> pd.DataFrame:
    """Each synthetic family's severity-averaged dAPE against dAPE on its matched 4Seasons condition."""
    mapping = SYNTHETIC_TO_REAL if mapping is None else mapping
    rows = []
    for synthetic, real in mapping.items():
        branch = Branch.CLEAN.value if synthetic == "clean" else Branch.COMPOUND.value
        syn = paired[(paired["branch"] == branch) & (paired["condition"] == synthetic)]
        if branch == Branch.CLEAN.value:
            syn = syn[syn["sequence"].astype(str) == "00"]
        rea = mean_margin(paired, Branch.REAL.value, real)
        syn_margin = float(syn["delta"].mean()) if len(syn) else np.nan
        rows.append({"synthetic_condition": synthetic, "real_condition": real,
                     "synthetic_margin": syn_margin, "n_synthetic": len(syn),
                     "real_margin": rea["margin"], "n_real": rea["n"],
                     "same_sign": bool(np.sign(syn_margin) == np.sign(rea["margin"]))
                     if len(syn) and rea["n"] else pd.NA})
    return pd.DataFrame(rows)


def proxy_ladder(paired: pd.DataFrame, ladder: dict[str, dict[Branch, str]] | None = None) -> pd.DataFrame:
    """Severity-averaged dAPE at each rung (image-space, geometry-aware, compound, real) per real condition."""
    ladder = PROXY_LADDER if ladder is None else ladder
    rows = []
    for real, rungs in ladder.items():
        for branch, condition in rungs.items():
            margin = mean_margin(paired, Branch(branch).value, condition)
            rows.append({"real_condition": real, "rung": Branch(branch).value, "condition": condition, **margin})
    return pd.DataFrame(rows)


def rain_severity_example(table: pd.DataFrame, metric: str = "ape_rmse") -> pd.DataFrame:
    """DROID and DPVO conditional APE over geometry-aware rain severities (wide, severity-indexed)."""
    rain = table[table["branch"] == Branch.GEOMETRY_AWARE.value]
    curves = {m.value: severity_curve(rain, m.value, "rain", metric) for m in LEARNED}
    return pd.DataFrame(curves)


def exceed_fraction(table: pd.DataFrame, threshold: float, branches: tuple[Branch, ...],
                    metric: str = "ape_rmse") -> pd.DataFrame:
    """Share of valid learned-method runs per branch whose conditional metric exceeds ``threshold``."""
    _check(table, metric)
    rows = _valid(table[table["branch"].isin([Branch(b).value for b in branches])
                        & table["method"].isin([m.value for m in LEARNED])], metric)
    grouped = rows.groupby(["branch", "method"], observed=True)[metric]
    return pd.DataFrame({"n_valid": grouped.size(), "n_above": grouped.apply(lambda v: int((v > threshold).sum()))}
                        ).assign(share=lambda f: f["n_above"] / f["n_valid"]).reset_index()
