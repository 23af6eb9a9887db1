"""The claims ledger: every claim of the paper checked by code on the archive, as published and corrected.

Each claim (``analysis.archive.ledger_claims``) names a check here. A check reads one :class:`View` of the evidence
(the run table under the time association the paper used, or the frame-index corrected one) and returns a
:class:`Finding`: the value it computed and whether the sentence holds on that view. The verdict of a
claim is computed from its findings (:func:`verdict`), never typed. The numbers page and the audit's
survival count are views of the evaluated ledger (:func:`numbers_view`, :func:`survival_sentences`).

The degenerate-run analysis (a tracked / drifted / degenerate / failed verdict per run, judged against each sequence's
null: ``analysis.core.degeneracy``) plugs in as a third view, ``evaluate_ledger(..., degenerate=View(...))``; without
it every claim says "not assessed".
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import pandas as pd

from analysis.archive import numbers
from analysis.archive import statistics as st
from analysis.archive.ledger_claims import OTHER_CLAIMS, PUBLISHED_QUOTES, LedgerClaim
from analysis.archive.published_values import published_by_id
from runners.config import shared_dir

TEX_NAME = "failure_or_drift.tex"
NOT_ASSESSED = "not assessed"


def tex_path() -> Path | None:
    """The paper's source (``<shared>/paper/failure_or_drift.tex``), if present."""
    shared = shared_dir()
    path = shared / "paper" / TEX_NAME if shared is not None else None
    return path if path is not None and path.is_file() else None


def tex_inputs() -> list[Path]:
    """The paper's source as a page input when it is here; none when it is not (the ledger then says each claim's
    line was not located, and its sidecar lists no source it did not read)."""
    path = tex_path()
    return [path] if path is not None else []


def quote_pattern(quote: str) -> re.Pattern[str]:
    """The quote as a regex that allows any whitespace (line breaks included) between its words."""
    return re.compile(r"\s+".join(re.escape(word) for word in quote.split()))


def tex_reference(quote: str, tex: str) -> str | None:
    """``failure_or_drift.tex:<line> (<section title>)`` where the quote starts, else None (not in the paper)."""
    match = quote_pattern(quote).search(tex)
    if match is None:
        return None
    line = tex.count("\n", 0, match.start()) + 1
    sections = [m for m in re.finditer(r"\\(?:sub)?section\*?\{(.+?)\}", tex[:match.start()])]
    section = sections[-1].group(1) if sections else ("Abstract" if "\\begin{abstract}" in tex[:match.start()] else "")
    return f"{TEX_NAME}:{line}" + (f" ({section})" if section else "")


@dataclass(frozen=True)
class Evidence:
    """What every view shares: the stamp audit (frame lists vs ground truth) and the archive's root."""

    stamps: pd.DataFrame | None = None
    archive_root: Path | None = None


@dataclass(frozen=True)
class View:
    """One version of the run table (as published / corrected / degenerate-aware) and what derives from it."""

    name: str
    table: pd.DataFrame
    evidence: Evidence = field(default_factory=Evidence)
    metric: str = "ape_rmse"

    @cached_property
    def values(self) -> dict[str, Any]:
        return numbers.reproduce_values(self.table, self.metric)

    @cached_property
    def paired(self) -> pd.DataFrame:
        return st.paired_delta(self.table, self.metric)

    @cached_property
    def wins(self) -> pd.DataFrame:
        return st.win_counts(self.paired).set_index("branch")


@dataclass(frozen=True)
class Finding:
    """What a check computed on one view and whether the claim holds there (None: the data cannot say)."""

    value: str
    holds: bool | None
    note: str = ""

    def __post_init__(self) -> None:
        if self.holds is not None and not isinstance(self.holds, bool):  # numpy / pandas booleans
            object.__setattr__(self, "holds", None if pd.isna(self.holds) else bool(self.holds))


class ClaimVerdict(str, Enum):
    """A claim's verdict, computed from its findings."""

    HOLDS = "holds"
    FAILS_CORRECTED = "fails under the corrected evaluation"
    NOT_REPRODUCED = "not reproduced: the archive contradicts it"
    ARCHIVED_ONLY = "agrees, archived metrics only (no ground truth here)"
    NOT_VERIFIABLE = "not verifiable from the archive"


def verdict(claim: LedgerClaim, published: Finding, corrected: Finding) -> ClaimVerdict:
    """Not reproducible as published, then failing after the correction, then archived-only, else holds."""
    if published.holds is None:
        return ClaimVerdict.NOT_VERIFIABLE
    if not published.holds:
        return ClaimVerdict.NOT_REPRODUCED
    if corrected.holds is False:
        return ClaimVerdict.FAILS_CORRECTED
    return ClaimVerdict.ARCHIVED_ONLY if claim.archived_only else ClaimVerdict.HOLDS


def _fraction(n: int, m: int) -> str:
    return f"{int(n)}/{int(m)}"


def _wins(view: View, branch: str, method: str) -> tuple[int, int]:
    if branch not in view.wins.index:
        return 0, 0
    return int(view.wins.loc[branch, f"{method}_wins"]), int(view.wins.loc[branch, "n_paired"])


def _majority(view: View, branch: str) -> str | None:
    dpvo, n = _wins(view, branch, "dpvo")
    droid, _ = _wins(view, branch, "droid")
    if n == 0 or dpvo == droid:
        return None
    return "dpvo" if dpvo > droid else "droid"


def _published(claim_id: str) -> Callable[[View], Finding]:
    item = published_by_id()[claim_id]

    def check(view: View) -> Finding:
        value = view.values.get(claim_id)
        return Finding(numbers.format_value(item, value), numbers.agrees(item, value))
    return check


def design_variants(view: View) -> Finding:
    cells = view.table[view.table["sequence"].astype(str) == "00"]
    counts = {b: len(cells[cells["branch"] == b][["condition", "severity"]].drop_duplicates())
              for b in ("image_space", "geometry_aware", "compound")}
    total = sum(counts.values())
    return Finding(f"{total} = {counts['image_space']} / {counts['geometry_aware']} / {counts['compound']}",
                   (total, counts["image_space"], counts["geometry_aware"], counts["compound"]) == (115, 65, 35, 15))


def design_families(view: View) -> Finding:
    fams = {b: view.table.loc[view.table["branch"] == b, "condition"].nunique()
            for b in ("image_space", "geometry_aware", "compound")}
    return Finding(" / ".join(str(v) for v in fams.values()), tuple(fams.values()) == (13, 7, 3))


def clean_sequences(view: View) -> Finding:
    n = view.table.loc[view.table["branch"] == "clean", "sequence"].nunique()
    return Finding(str(n), n == 11)


def fourseasons_sequences(view: View) -> Finding:
    real = view.table[view.table["branch"] == "real"]
    return Finding(f"{real['sequence'].nunique()} ({', '.join(sorted(real['condition'].unique()))})",
                   real["sequence"].nunique() == 4)


def executions(view: View) -> Finding:
    t = view.table
    attempted = int(t["run_dir"].notna().sum())
    trajectories = int(t["est_path"].notna().sum()) if "est_path" in t else 0
    return Finding(f"{attempted} executed cells, {trajectories} with a trajectory file", attempted > 350,
                   f"'more than 350' holds for executed cells; there are exactly {trajectories} trajectory files")


_GPU_MODEL = re.compile(r"\b[AH]100\b")
_CUDA = re.compile(r"cuda", re.I)


def hardware(view: View) -> Finding:
    root = view.evidence.archive_root
    if root is None:
        return Finding("archive not given", None)
    counts = {"gpu_model": 0, "cuda_learned": 0, "cuda_orb": 0, "logs": 0}
    for row in view.table[view.table["run_dir"].notna()].itertuples():
        log = Path(root) / row.run_dir / "system_output_00000.txt"
        if not log.is_file():
            continue
        text = log.read_text(errors="replace")
        counts["logs"] += 1
        counts["gpu_model"] += bool(_GPU_MODEL.search(text))
        counts["cuda_orb" if row.method == "orb" else "cuda_learned"] += bool(_CUDA.search(text))
    return Finding(f"{counts['logs']} run logs: {counts['gpu_model']} name an A100/H100, {counts['cuda_learned']} "
                   f"learned-tracker logs mention CUDA, {counts['cuda_orb']} ORB-SLAM2 logs do", None,
                   "the GPU model is not recorded in the archive")


def one_execution(view: View) -> Finding:
    import json
    extra = 0
    logged = 0
    for text in view.table["alternatives"].dropna():
        alternatives = json.loads(text)
        extra += any(a.get("in_archive") for a in alternatives)
        logged += sum(a.get("exp_status") == "completed" for a in alternatives)
    return Finding(f"{extra} cells with a second archived run folder", extra == 0,
                   f"{logged} further experiment-log rows say 'completed' without an archived folder")


def subsampled(view: View) -> Finding:
    stamps = view.evidence.stamps
    if stamps is None or stamps.empty:
        return Finding("stamp audit not given", None)
    n_sub, n_trunc = int(stamps["subsampled"].sum()), int(stamps["truncated"].sum())
    return Finding(f"{n_sub} subsampled, {n_trunc} truncated of {len(stamps)} frame lists", n_sub > 0,
                   "the frame lists skip no frame; some end early (truncated)")


def valid_rate_definition(view: View) -> Finding:
    rates = {d: st.valid_run_rate(view.table, d).set_index(["branch", "method"]) for d in st.Denominator}
    key = ("geometry_aware", "orb")
    if key not in rates[st.Denominator.ARCHIVED_ATTEMPTS].index:
        return Finding("no ORB-SLAM2 geometry-aware runs", None)
    a = rates[st.Denominator.ARCHIVED_ATTEMPTS].loc[key]
    c = rates[st.Denominator.INCLUDING_CRASHES].loc[key]
    crashed = int(c["n_attempts"] - a["n_attempts"])
    return Finding(f"{_fraction(a['n_valid'], a['n_attempts'])} over archived trajectories; "
                   f"{_fraction(c['n_valid'], c['n_attempts'])} counting the {crashed} crashed runs",
                   crashed == 0,
                   "V_r is defined for every attempted run (0 when no evaluable trajectory is returned), and a "
                   "crashed run was attempted and archived (its log is there): the definition implies "
                   f"{_fraction(c['n_valid'], c['n_attempts'])}, the printed rate uses {_fraction(a['n_valid'], a['n_attempts'])}")


def _valid(view: View, branch: str, method: str) -> tuple[int, int]:
    rates = st.valid_run_rate(view.table).set_index(["branch", "method"])
    if (branch, method) not in rates.index:
        return 0, 0
    row = rates.loc[(branch, method)]
    return int(row["n_valid"]), int(row["n_attempts"])


def learned_drift(view: View) -> Finding:
    synth = ("image_space", "geometry_aware", "compound")
    learned_ok = all(_valid(view, b, m)[0] == _valid(view, b, m)[1] > 0 for b in synth for m in ("dpvo", "droid"))
    orb = [_valid(view, b, "orb") for b in synth]
    orb_fails = sum(n - v for v, n in orb)
    share = st.exceed_fraction(view.table, 100.0, (st.Branch.GEOMETRY_AWARE, st.Branch.COMPOUND), view.metric)
    above = int(share["n_above"].sum())
    return Finding(f"learned valid in every synthetic attempt: {learned_ok}; ORB-SLAM2 invalid in {orb_fails} "
                   f"synthetic attempts; {above} learned runs above 100 m", learned_ok and orb_fails > 0 and above > 0)


def exceeds_100m(view: View) -> Finding:
    share = st.exceed_fraction(view.table, 100.0, (st.Branch.GEOMETRY_AWARE, st.Branch.COMPOUND), view.metric)
    if share.empty:
        return Finding("no valid learned runs", None)
    text = ", ".join(f"{r.method} {r.branch} {int(r.n_above)}/{int(r.n_valid)}" for r in share.itertuples())
    return Finding(text, bool((share["share"] > 0.5).all()), "'frequently' read as: in more than half of the valid "
                   "runs of each learned tracker in each branch")


def brightness_jpeg(view: View) -> Finding:
    rows = view.table[(view.table["branch"] == "image_space") & (view.table["method"] == "orb")]
    rates = st.valid_run_rate(rows, by=("condition",)).set_index("condition")["rate"]
    overall = _valid(view, "image_space", "orb")
    base = overall[0] / overall[1] if overall[1] else math.nan
    chosen = {c: float(rates.get(c, math.nan)) for c in ("brightness", "jpeg_compression")}
    return Finding(", ".join(f"{c} {v:.2f}" for c, v in chosen.items()) + f" vs branch {base:.2f}",
                   all(v >= 0.8 and v > base for v in chosen.values()),
                   "'substantially less destructive' read as: ORB-SLAM2 valid-run rate >= 0.8 and above the "
                   "image-space branch's rate")


def clean_no_stable_order(view: View) -> Finding:
    v = view.values
    return Finding(f"DPVO better on 01: {v.get('clean_dpvo_better_01')}; DROID-SLAM better on 08: "
                   f"{v.get('clean_droid_better_08')}", bool(v.get("clean_dpvo_better_01") and v.get("clean_droid_better_08")))


def box1(view: View) -> Finding:
    per_seq = st.clean_per_sequence(view.table, view.metric)
    valid = [_valid(view, "clean", m) for m in ("orb", "dpvo", "droid")]
    spread = (per_seq.max() / per_seq.min()).round(1).to_dict() if len(per_seq) else {}
    ratios = ", ".join(f"{method} {ratio}" for method, ratio in spread.items()) or "none"  # a sentence, not a dict repr
    return Finding(f"clean valid {', '.join(_fraction(*x) for x in valid)}; max/min clean APE per method {ratios}",
                   all(v == n == 11 for v, n in valid) and bool(spread) and all(s > 10 for s in spread.values()),
                   "'vary strongly by route' read as: each method's worst clean APE is > 10x its best")


def empty_noise_snow(view: View) -> Finding:
    rows = view.table[(view.table["branch"] == "image_space") & (view.table["method"] == "orb")]
    fams = ("gaussian_noise", "impulse_noise", "shot_noise", "snow")
    empty = {f: int((rows[rows["condition"] == f]["status"] == "EMPTY").sum()) for f in fams}
    n = {f: int((rows["condition"] == f).sum()) for f in fams}
    return Finding(", ".join(f"{f} {empty[f]}/{n[f]} empty" for f in fams),
                   all(n[f] and empty[f] > n[f] / 2 for f in fams))


def ordering_changes(view: View) -> Finding:
    image, geometry, compound = (_majority(view, b) for b in ("image_space", "geometry_aware", "compound"))
    return Finding(f"majority winner: image-space {image}, geometry-aware {geometry}, compound {compound}",
                   image is not None and geometry is not None and image != geometry)


def win_triple(view: View) -> Finding:
    got = (_wins(view, "image_space", "dpvo"), _wins(view, "geometry_aware", "droid"), _wins(view, "compound", "droid"))
    text = ", ".join(_fraction(*g) for g in got)
    return Finding(text, text == "30/43, 33/33, 14/15")


def reversal_systematic(view: View) -> Finding:
    image = view.paired[view.paired["branch"] == "image_space"]
    by_family = image.groupby("condition")["winner"].agg(lambda w: (w == "dpvo").mean() > 0.5).astype(bool)
    geometry_all = _wins(view, "geometry_aware", "droid")
    if by_family.empty:
        return Finding("no paired image-space setting", None)
    return Finding(f"{int(by_family.sum())} of {len(by_family)} image-space families mostly favor DPVO; "
                   f"geometry-aware DROID-SLAM {_fraction(*geometry_all)}",
                   bool(len(by_family)) and by_family.mean() > 0.5 and geometry_all[0] == geometry_all[1] > 0)


def would_select_dpvo(view: View) -> Finding:
    rows = view.paired[(view.paired["branch"] == "image_space") & view.paired["condition"].isin(["brightness", "contrast"])]
    dpvo = int((rows["winner"] == "dpvo").sum())
    return Finding(f"DPVO lower APE in {dpvo}/{len(rows)} brightness and contrast settings", bool(len(rows)) and dpvo > len(rows) / 2)


def box2(view: View) -> Finding:
    image = _wins(view, "image_space", "dpvo")
    geometry, compound = _wins(view, "geometry_aware", "droid"), _wins(view, "compound", "droid")
    return Finding(f"DPVO {_fraction(*image)} image-space; DROID-SLAM {_fraction(*geometry)} geometry-aware, "
                   f"{_fraction(*compound)} compound",
                   image[1] > 0 and image[0] > image[1] / 2 and geometry[0] == geometry[1] > 0 and compound[0] > compound[1] / 2)


def droid_geometry_compound(view: View) -> Finding:
    geometry, compound = _wins(view, "geometry_aware", "droid"), _wins(view, "compound", "droid")
    return Finding(f"{_fraction(*geometry)}, {_fraction(*compound)}",
                   (_fraction(*geometry), _fraction(*compound)) == ("33/33", "14/15"))


def rho_method_dependent(view: View) -> Finding:
    rhos = st.severity_correlations(view.table, view.metric).pivot(index="geometry_condition", columns="method", values="rho")
    differ = [c for c in rhos.index if rhos.loc[c].notna().all() and (rhos.loc[c] > 0).nunique() > 1]
    return Finding(f"families whose rho differs in sign between DPVO and DROID-SLAM: {', '.join(differ) or 'none'}",
                   bool(differ) if rhos.notna().any().any() else None)


def severity_not_difficulty(view: View) -> Finding:
    s1, s5 = view.values.get("rain_droid_s1"), view.values.get("rain_droid_s5")
    if s1 is None or s5 is None or math.isnan(s1) or math.isnan(s5):
        return Finding("not computable", None)
    return Finding(f"DROID-SLAM rain APE {s1:.1f} m at severity 1, {s5:.1f} m at 5", s5 < s1)


def box3(view: View) -> Finding:
    a, b = rho_method_dependent(view), severity_not_difficulty(view)
    return Finding(f"{a.value}; {b.value}", None if a.holds is None or b.holds is None else a.holds and b.holds)


def fig3a_image_rung(view: View) -> Finding:
    ladder = st.proxy_ladder(view.paired)
    rung = ladder[ladder["rung"] == "image_space"].drop_duplicates("condition")
    text = ", ".join(f"{r.condition} {r.margin:+.2f} m" for r in rung.itertuples())
    return Finding(text, bool(len(rung)) and bool((rung["margin"] < 0).all()),
                   "the figure draws the image-space rung below zero (DPVO better)")


def transfer_pattern(view: View) -> Finding:
    t = st.transfer_margins(view.paired).set_index("synthetic_condition")
    want = {"rain+contrast": True, "fog+contrast": True, "brightness+contrast": False}
    if not set(want) <= set(t.index) or t.loc[list(want), "same_sign"].isna().any():
        return Finding("not computable", None)
    got = {c: bool(t.loc[c, "same_sign"]) for c in want}
    return Finding(", ".join(f"{c}: {'same' if s else 'opposite'} sign" for c, s in got.items()), got == want)


def agreement_not_transfer(view: View) -> Finding:
    rho = view.values.get("rho_dpvo_low_light")
    t = st.transfer_margins(view.paired).set_index("synthetic_condition")
    same = t.loc["brightness+contrast", "same_sign"] if "brightness+contrast" in t.index else pd.NA
    if rho is None or pd.isna(same):
        return Finding("not computable", None)
    return Finding(f"DPVO rho low light = {rho:.2f}; brightness+contrast vs evening same sign: {bool(same)}",
                   rho >= 0.9 and not bool(same))


CHECKS: dict[str, Callable[[View], Finding]] = {
    **{f"published:{cid}": _published(cid) for cid in PUBLISHED_QUOTES},
    **{f.__name__: f for f in (design_variants, design_families, clean_sequences, fourseasons_sequences, executions,
                               hardware, one_execution, subsampled, valid_rate_definition, learned_drift,
                               exceeds_100m, brightness_jpeg, clean_no_stable_order, box1, empty_noise_snow,
                               ordering_changes, win_triple, reversal_systematic, would_select_dpvo, box2,
                               droid_geometry_compound, rho_method_dependent, severity_not_difficulty, box3,
                               fig3a_image_rung, transfer_pattern, agreement_not_transfer)},
}


def all_claims() -> tuple[LedgerClaim, ...]:
    """Every claim of the ledger: the published numeric values first, then the others."""
    published = published_by_id()
    numeric = tuple(LedgerClaim(cid, section, quote, kind, data, f"published:{cid}",
                                numbers.format_value(published[cid], published[cid].value), archived)
                    for cid, (section, quote, kind, data, archived) in PUBLISHED_QUOTES.items())
    return numeric + OTHER_CLAIMS


def _survives(finding: Finding | None) -> str:
    if finding is None or finding.holds is None:
        return NOT_ASSESSED if finding is None else "not computable"
    return "yes" if finding.holds else "no"


def evaluate_ledger(published: View, corrected: View, degenerate: View | None = None,
                    tex: str | None = None) -> pd.DataFrame:
    """One row per claim: where it is, what it rests on, the values on each view and the computed verdict.

    ``degenerate``: the run table with the degenerate-run analysis applied (issue 11); None leaves the
    column "not assessed" for every claim (missing stays missing, never guessed).
    """
    if tex is None:
        path = tex_path()
        tex = path.read_text(encoding="utf-8") if path is not None else ""
    rows = []
    for claim in all_claims():
        check = CHECKS[claim.check]
        as_published, after = check(published), check(corrected)
        on_degenerate = check(degenerate) if degenerate is not None else None
        rows.append({
            "claim_id": claim.claim_id, "section": claim.section, "type": claim.type.value,
            "statement": claim.quote, "tex": tex_reference(claim.quote, tex) if tex else None,
            "data": claim.data, "check": f"analysis.archive.ledger.{getattr(check, '__name__', claim.check)}"
            if not claim.check.startswith("published:") else f"analysis.archive.numbers.reproduce_values[{claim.claim_id}]",
            "published": claim.published, "reproduced": as_published.value, "holds_as_published": as_published.holds,
            "reproduced_corrected": after.value, "holds_corrected": after.holds,
            "survives_corrected": _survives(after), "survives_degenerate": _survives(on_degenerate),
            "archived_only": claim.archived_only,
            "verdict": verdict(claim, as_published, after).value,
            "note": "; ".join(n for n in dict.fromkeys([as_published.note, after.note]) if n),
        })
    return pd.DataFrame(rows)


def verdict_counts(ledger: pd.DataFrame) -> pd.Series:
    """Claims per verdict (every verdict listed, zero included)."""
    return ledger["verdict"].value_counts().reindex([v.value for v in ClaimVerdict], fill_value=0)


def numbers_view(ledger: pd.DataFrame) -> pd.DataFrame:
    """The numbers page: the numeric claims with a published value, published vs reproduced."""
    numeric = ledger[ledger["check"].str.startswith("analysis.archive.numbers")]
    return numeric[["claim_id", "section", "statement", "published", "reproduced", "holds_as_published",
                    "reproduced_corrected", "verdict"]].reset_index(drop=True)


def survival_sentences(ledger: pd.DataFrame) -> list[str]:
    """The audit's survival count, read off the ledger, and one sentence per claim the correction breaks."""
    counts = verdict_counts(ledger)
    failing = ledger[ledger["verdict"] == ClaimVerdict.FAILS_CORRECTED.value]
    sentences = [f"Of the paper's {len(ledger)} claims in the ledger, "
                 + "; ".join(f"{int(n)} {v}" for v, n in counts.items() if n) + "."]
    for r in failing.itertuples():
        sentences.append(f"{r.section} — \"{r.statement}\": as published {r.reproduced}; corrected "
                         f"{r.reproduced_corrected}.")
    return sentences


CONCLUSIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "Failure or drift": ("ORB-SLAM2 fails explicitly, the learned trackers keep going and drift",
                         ("abstract_drift", "contribution_1_failure_vs_drift", "box1_corruption", "exceeds_100m",
                          "conclusion_failure_vs_drift")),
    "Fidelity changes the preferred tracker": ("image-space corruptions favor DPVO, physically structured ones DROID-SLAM",
                                               ("abstract_ordering", "contribution_3", "reversal_systematic", "box2",
                                                "conclusion_mostly_dpvo")),
    "No single relationship across proxy layers": ("correlations and severity depend on tracker and condition",
                                                   ("no_method_independent_mapping", "box3")),
    "Transfer to real conditions": ("rain and winter keep the compound-proxy ordering, evening reverses it",
                                    ("abstract_transfer", "intro_transfer", "box4", "transfer_same_sign")),
}


def findings_markdown(ledger: pd.DataFrame, ledger_href: str = "paper_ledger.html") -> str:
    """A short summary of which of the paper's conclusions hold and which fail, and why (from the ledger)."""
    by_id = ledger.set_index("claim_id")
    lines = []
    for title, (gist, ids) in CONCLUSIONS.items():
        rows = by_id.loc[[i for i in ids if i in by_id.index]]
        if rows.empty:
            continue
        verdicts = rows["verdict"].value_counts()
        worst = next((v.value for v in (ClaimVerdict.NOT_REPRODUCED, ClaimVerdict.FAILS_CORRECTED, ClaimVerdict.NOT_VERIFIABLE,
                                        ClaimVerdict.ARCHIVED_ONLY, ClaimVerdict.HOLDS) if v.value in verdicts), "")
        example = rows[rows["verdict"] == worst].iloc[0]
        why = (f"as published {example['reproduced']}; corrected {example['reproduced_corrected']}"
               if worst == ClaimVerdict.FAILS_CORRECTED.value else example["reproduced"])
        lines.append(f"- **{title}** ({gist}): {worst} — {len(rows)} claims, "
                     + ", ".join(f"{n} {v}" for v, n in verdicts.items()) + f". E.g. {example['section']}: {why}.")
    counts = verdict_counts(ledger)
    head = (f"The [claims ledger]({ledger_href}) checks {len(ledger)} claims of the paper against the authors' "
            f"archive: " + ", ".join(f"{int(n)} {v}" for v, n in counts.items() if n) + ". \"Corrected\" is the "
            "[audit](paper_audit.html)'s re-evaluation that pairs each pose with its own frame's ground truth; "
            "the numbers are on the [numbers page](paper_numbers.html).")
    return head + "\n\n" + "\n".join(lines)


def build_views(table: pd.DataFrame, corrected_table: pd.DataFrame, stamps: pd.DataFrame | None,
                archive_root: Path | None, metric: str = "ape_rmse") -> tuple[View, View]:
    """The as-published and corrected views sharing one :class:`Evidence`."""
    evidence = Evidence(stamps=stamps, archive_root=Path(archive_root) if archive_root is not None else None)
    return (View("as_published", table, evidence, metric), View("corrected", corrected_table, evidence, metric))


HUMAN_COLUMNS: dict[str, str] = {
    "section": "Where", "statement": "Claim (quoted from the paper)", "tex": "Source line", "type": "Kind",
    "published": "Published", "reproduced": "Reproduced (as published: time association)",
    "reproduced_corrected": "Reproduced (corrected: frame index)", "survives_corrected": "Survives the correction",
    "survives_degenerate": "Survives the degenerate-run analysis", "verdict": "ClaimVerdict", "data": "Rests on",
    "check": "Checked by", "note": "Note", "claim_id": "Id", "holds_as_published": "Holds as published",
}


def readable(ledger: pd.DataFrame, columns: tuple[str, ...] = (
        "section", "statement", "published", "reproduced", "reproduced_corrected", "survives_corrected",
        "survives_degenerate", "verdict", "tex", "data", "check", "note")) -> pd.DataFrame:
    """The ledger with human column names, for display."""
    return ledger[list(columns)].rename(columns=HUMAN_COLUMNS)


@dataclass(frozen=True)
class LedgerRun:
    """Everything a page that shows the ledger needs: both run tables, the re-evaluation and the ledger."""

    table: pd.DataFrame
    reevaluated: pd.DataFrame
    corrected: pd.DataFrame
    stamps: pd.DataFrame
    ground_truths: dict
    claims: pd.DataFrame


# The degenerate-run analysis' hook: maps the corrected run table (its verdicts judged against each run's null,
# analysis.core.degeneracy) to one where every run judged degenerate is no longer a valid run
# (``degeneracy.informative_only``). None: not assessed (the ledger column says so, nothing is guessed).
DegenerateAnalysis = Callable[[pd.DataFrame], pd.DataFrame]


def compute(archive_root: Path, kitti_poses: str | Path | None = None, *, convention: Any = None, workers: int = 2,
            metric: str = "ape_rmse", rpe_delta_m: float = 100.0,
            degenerate: DegenerateAnalysis | None = None) -> LedgerRun:
    """Evaluate the archive (cached), re-evaluate it by frame index (cached), audit its stamps, run the ledger."""
    from analysis.archive import audit
    from analysis.archive.archive_layout import locate_runs
    from analysis.archive.ground_truth import load_ground_truths
    from analysis.archive.run_table import build_run_table
    from runners.config import resolve_inputs
    table = build_run_table(archive_root, kitti_poses or None, workers=workers, progress=False, convention=convention)
    truths = load_ground_truths(archive_root, kitti_poses or resolve_inputs().kitti_poses, locate_runs(archive_root))
    reevaluated = audit.reevaluate_table(table, archive_root, truths, rpe_delta_m=rpe_delta_m, workers=workers,
                                         progress=False, convention=convention)
    corrected = audit.corrected_run_table(table, reevaluated, truths, convention)
    stamps = audit.stamp_audit(table, archive_root, truths, progress=False)
    published, after = build_views(table, corrected, stamps, archive_root, metric)
    degenerate_view = (View("degenerate", degenerate(corrected), published.evidence, metric)
                       if degenerate is not None else None)
    return LedgerRun(table, reevaluated, corrected, stamps, truths,
                     evaluate_ledger(published, after, degenerate=degenerate_view))
