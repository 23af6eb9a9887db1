"""The claims table (published vs reproduced, every quantitative claim) and the paper's result boxes."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from analysis.archive import statistics as st
from analysis.archive.published_values import PUBLISHED, ClaimKind, PublishedValue

_SYNTH = {"image_space": st.Branch.IMAGE_SPACE, "geometry_aware": st.Branch.GEOMETRY_AWARE,
          "compound": st.Branch.COMPOUND}


def _fraction(n: int, m: int) -> str:
    return f"{int(n)}/{int(m)}"


def _value(frame: pd.DataFrame, column: str, **where: Any) -> float:
    rows = frame
    for key, wanted in where.items():
        rows = rows[rows[key] == wanted]
    return float(rows[column].iloc[0]) if len(rows) else math.nan


def reproduce_values(table: pd.DataFrame, metric: str = "ape_rmse") -> dict[str, Any]:
    """Every claim's reproduced value, computed from the run table (NaN / None where the data lack it)."""
    out: dict[str, Any] = {}
    rates = st.valid_run_rate(table)
    for method in st.Method:
        row = rates[(rates["branch"] == "clean") & (rates["method"] == method.value)]
        out[f"clean_valid_{method.value}"] = (_fraction(row["n_valid"].iloc[0], row["n_attempts"].iloc[0])
                                              if len(row) else None)
    medians = st.clean_medians(table, metric)
    for method in st.Method:
        out[f"clean_median_{method.value}"] = _value(medians, "median", method=method.value)
    out["clean_max_orb"] = _value(medians, "max", method="orb")
    orb = medians[medians["method"] == "orb"]
    out["clean_max_orb_sequence"] = str(orb["max_sequence"].iloc[0]) if len(orb) else None
    out["clean_orb_lowest_median"] = bool(len(medians) and medians.loc[medians["median"].idxmin(), "method"] == "orb")
    per_seq = st.clean_per_sequence(table, metric)
    for seq, better, worse, claim in (("01", "dpvo", "droid", "clean_dpvo_better_01"),
                                      ("08", "droid", "dpvo", "clean_droid_better_08")):
        have = seq in per_seq.index and {better, worse} <= set(per_seq.columns)
        out[claim] = bool(have and per_seq.loc[seq, better] < per_seq.loc[seq, worse])
    learned = rates[rates["branch"].isin(list(_SYNTH)) & rates["method"].isin(["dpvo", "droid"])]
    out["learned_all_valid_synthetic"] = bool(len(learned) and (learned["n_valid"] == learned["n_attempts"]).all())
    for branch in _SYNTH:
        row = rates[(rates["branch"] == branch) & (rates["method"] == "orb")]
        out[f"orb_valid_{branch}"] = _fraction(row["n_valid"].iloc[0], row["n_attempts"].iloc[0]) if len(row) else None
    image_orb = table[(table["branch"] == "image_space") & (table["method"] == "orb")]
    out["orb_empty_image_space"] = int((image_orb["status"] == "EMPTY").sum())
    out["orb_sync_failure_image_space"] = int((image_orb["status"] == "UNASSOCIABLE").sum())
    out["orb_never_valid_image_space"] = ", ".join(st.never_valid_conditions(table, "orb", "image_space"))

    paired = st.paired_delta(table, metric)
    wins = st.win_counts(paired).set_index("branch")
    for branch, winner in (("image_space", "dpvo"), ("geometry_aware", "droid"), ("compound", "droid")):
        out[f"wins_{branch}"] = (_fraction(wins.loc[branch, f"{winner}_wins"], wins.loc[branch, "n_paired"])
                                 if branch in wins.index else None)
    always = st.conditions_always_won(paired, "image_space", "dpvo")
    out["image_space_dpvo_every_severity"] = bool({"brightness", "contrast"} <= set(always))
    rev = paired[(paired["branch"] == "compound") & (paired["winner"] == "dpvo")]
    out["reversal_compound"] = ", ".join(f"{r.condition} s{int(r.severity)}" for r in rev.itertuples())

    rhos = st.severity_correlations(table, metric)
    for r in rhos.itertuples():
        out[f"rho_{r.method}_{r.geometry_condition}"] = r.rho
    rain = st.rain_severity_example(table, metric)
    out["rain_droid_s1"] = float(rain["droid"].get(1, np.nan)) if "droid" in rain else math.nan
    out["rain_droid_s5"] = float(rain["droid"].get(5, np.nan)) if "droid" in rain else math.nan
    out["rain_dpvo_min"] = float(rain["dpvo"].min()) if "dpvo" in rain and rain["dpvo"].notna().any() else math.nan
    out["rain_dpvo_max"] = float(rain["dpvo"].max()) if "dpvo" in rain and rain["dpvo"].notna().any() else math.nan

    transfer = st.transfer_margins(paired)
    for r in transfer.itertuples():
        if r.synthetic_condition != "clean":
            out[f"margin_{r.synthetic_condition.replace('+', '_')}"] = r.synthetic_margin
            out[f"margin_{r.real_condition}"] = r.real_margin
    adverse = transfer[transfer["synthetic_condition"] != "clean"]
    known = adverse["same_sign"].dropna()
    out["transfer_same_sign"] = _fraction(int(known.astype(bool).sum()), len(known)) if len(known) else None
    return out


def agrees(published: PublishedValue, reproduced: Any) -> bool | None:
    """Whether a reproduced value equals the published one at the published precision (None: not computable)."""
    if reproduced is None or (isinstance(reproduced, float) and math.isnan(reproduced)):
        return None
    kind = ClaimKind(published.kind)
    if kind is ClaimKind.NUMBER:
        return bool(abs(float(reproduced) - float(published.value)) <= 0.5 * 10 ** -published.decimals + 1e-9)
    if kind is ClaimKind.LABEL:
        split = lambda text: {part.strip() for part in str(text).split(",") if part.strip()}  # noqa: E731
        return split(reproduced) == split(published.value)
    if kind is ClaimKind.FLAG:
        return bool(reproduced) is bool(published.value)
    return str(reproduced) == str(published.value)


def format_value(published: PublishedValue, value: Any) -> str:
    """A value printed the way the paper prints the published one."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "not computable"
    if ClaimKind(published.kind) is ClaimKind.NUMBER:
        return f"{float(value):.{published.decimals}f}"
    if ClaimKind(published.kind) is ClaimKind.FLAG:
        return "true" if bool(value) else "false"
    return str(value)


def claims_table(reproduced: dict[str, Any], published: tuple[PublishedValue, ...] = PUBLISHED) -> pd.DataFrame:
    """One row per published claim: statement, published, reproduced (as printed and raw), agreement."""
    rows = []
    for item in published:
        value = reproduced.get(item.claim_id)
        rows.append({"claim_id": item.claim_id, "section": item.section, "statement": item.statement,
                     "unit": item.unit, "published": format_value(item, item.value),
                     "reproduced": format_value(item, value), "reproduced_raw": value,
                     "agrees": agrees(item, value)})
    return pd.DataFrame(rows)


def compare_claims(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """Side-by-side reproduced values of several claims tables (e.g. as-published vs corrected)."""
    base = next(iter(tables.values()))[["claim_id", "statement", "published"]].copy()
    for name, frame in tables.items():
        base[f"{name}"] = frame["reproduced"].to_numpy()
        base[f"{name}_agrees"] = frame["agrees"].to_numpy()
    return base


def result_boxes(reproduced: dict[str, Any]) -> list[str]:
    """The paper's five result boxes restated as sentences generated from the reproduced values."""
    r = reproduced

    def num(key: str, decimals: int = 1) -> str:
        value = r.get(key)
        return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{decimals}f}"

    clean_all = all(str(r.get(f"clean_valid_{m.value}", "")).split("/")[0] == str(r.get(f"clean_valid_{m.value}", "")).split("/")[-1]
                    for m in st.Method)
    box1 = (f"{'All three systems return' if clean_all else 'Not all systems return'} evaluable trajectories "
            f"on clean KITTI (ORB-SLAM2 {r.get('clean_valid_orb')}, DPVO {r.get('clean_valid_dpvo')}, "
            f"DROID-SLAM {r.get('clean_valid_droid')}), with route-dependent error (median APE "
            f"{num('clean_median_orb')} / {num('clean_median_dpvo')} / {num('clean_median_droid')} m; ORB-SLAM2 reaches "
            f"{num('clean_max_orb')} m on sequence {r.get('clean_max_orb_sequence')}). Under corruption ORB-SLAM2 is valid in "
            f"{r.get('orb_valid_image_space')} image-space, {r.get('orb_valid_geometry_aware')} geometry-aware and "
            f"{r.get('orb_valid_compound')} compound attempts, while DPVO and DROID-SLAM "
            f"{'remain valid in every archived synthetic attempt' if r.get('learned_all_valid_synthetic') else 'do not remain valid in every archived synthetic attempt'}.")
    box2 = (f"DPVO has lower APE in {r.get('wins_image_space')} paired "
            f"image-space settings, DROID-SLAM in {r.get('wins_geometry_aware')} geometry-aware and "
            f"{r.get('wins_compound')} compound settings (settings favoring DPVO in the compound branch: "
            f"{r.get('reversal_compound') or 'none'}).")
    box3 = (f"Spearman rho between geometry-aware and compound severity curves is "
            f"{num('rho_dpvo_low_light', 2)} / {num('rho_dpvo_rain', 2)} / {num('rho_dpvo_fog', 2)} for DPVO and "
            f"{num('rho_droid_low_light', 2)} / {num('rho_droid_rain', 2)} / {num('rho_droid_fog', 2)} for DROID-SLAM "
            f"(low light / rain / fog); under geometry-aware rain DROID-SLAM APE goes from {num('rain_droid_s1')} m at "
            f"severity 1 to {num('rain_droid_s5')} m at severity 5 while DPVO stays between {num('rain_dpvo_min')} and "
            f"{num('rain_dpvo_max')} m.")
    box4 = (f"The compound-proxy ordering holds on real data in "
            f"{r.get('transfer_same_sign')} adverse conditions (rain+contrast {num('margin_rain_contrast', 2)} m vs rainy "
            f"{num('margin_rainy', 2)} m; fog+contrast {num('margin_fog_contrast', 2)} m vs winter "
            f"{num('margin_winter', 2)} m; brightness+contrast {num('margin_brightness_contrast', 2)} m vs evening "
            f"{num('margin_evening', 2)} m; positive favors DROID-SLAM).")
    box5 = (("Image-space effects mostly favor DPVO" if _majority(r.get("wins_image_space"))
             else "Image-space effects do not mostly favor DPVO")
            + ", while geometry-aware and compound effects "
            + ("mostly favor DROID-SLAM" if _majority(r.get("wins_geometry_aware")) and _majority(r.get("wins_compound"))
               else "do not both mostly favor DROID-SLAM") + ".")
    return [box1, box2, box3, box4, box5]


def _majority(fraction: str | None) -> bool:
    if not fraction or "/" not in str(fraction):
        return False
    n, m = (int(x) for x in str(fraction).split("/"))
    return m > 0 and n > m / 2


def boxes_markdown(boxes: list[str], titles: tuple[str, ...] = (
        "Fail or drift", "Fidelity and tracker selection", "Consistency across proxy layers",
        "Transfer to real conditions", "Conclusion")) -> str:
    """Result boxes as Markdown block quotes, each headed by its title."""
    return "\n\n".join(f"> **{title}.** {text}" for title, text in zip(titles, boxes))


def survival(compared: pd.DataFrame, reference: str, corrected: str) -> pd.DataFrame:
    """Per claim: does it still agree with the paper after the correction? (from ``compare_claims``)."""
    out = compared[["claim_id", "statement", "published", reference, corrected]].copy()
    ref_ok, cor_ok = compared[f"{reference}_agrees"], compared[f"{corrected}_agrees"]
    out["verdict"] = np.select(
        [ref_ok.eq(True) & cor_ok.eq(True), ref_ok.eq(True) & cor_ok.eq(False), cor_ok.isna()],
        ["survives", "does not survive", "not computable"], default="did not reproduce before correction")
    return out


def survival_sentences(table: pd.DataFrame, reference: str, corrected: str) -> list[str]:
    """One sentence per claim whose value changes under the correction, and a count of those that do not."""
    changed = table[table[reference] != table[corrected]]
    sentences = [f"{len(table) - len(changed)} of {len(table)} claims keep their reproduced value; "
                 f"{int((table['verdict'] == 'survives').sum())} still agree with the paper at its precision, "
                 f"{int((table['verdict'] == 'does not survive').sum())} no longer do."]
    for r in changed.itertuples():
        sentences.append(f"{r.statement}: published {r.published}, reproduced as published "
                         f"{getattr(r, reference)}, after correction {getattr(r, corrected)} ({r.verdict}).")
    return sentences


def bullets(sentences: list[str]) -> str:
    """Sentences as a Markdown bullet list."""
    return "\n".join(f"- {sentence}" for sentence in sentences)
