"""The claims ledger: every quote is in the paper, every claim has a check, verdicts are computed from data."""
from __future__ import annotations

import pandas as pd
import pytest

from analysis.archive import ledger
from analysis.archive.ledger import ClaimVerdict, Finding, View
from analysis.archive.ledger_claims import ClaimType, LedgerClaim
from analysis.archive.published_values import PUBLISHED

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


@pytest.fixture(scope="module")
def tex(shared):
    path = shared / "paper" / ledger.TEX_NAME
    if not path.is_file():
        pytest.skip(f"{path} absent")
    return path.read_text(encoding="utf-8")


def test_every_quote_is_in_the_paper_with_its_line(tex):
    for claim in ledger.all_claims():
        reference = ledger.tex_reference(claim.quote, tex)
        assert reference is not None, f"{claim.claim_id}: quote not found in the .tex: {claim.quote!r}"
        line = int(reference.split(":")[1].split()[0])
        assert claim.quote.split()[0] in tex.splitlines()[line - 1], claim.claim_id


def test_a_quote_not_in_the_paper_is_caught(tex):
    assert ledger.tex_reference("DPVO has lower APE in 31 of 43", tex) is None


def test_ledger_covers_every_published_value_the_issue_items_and_every_part_of_the_paper():
    claims = ledger.all_claims()
    ids = {c.claim_id for c in claims}
    assert {p.claim_id for p in PUBLISHED} <= ids
    assert {"design_variants", "fourseasons_sequences", "executions", "exceeds_100m", "brightness_jpeg",
            "one_execution", "hardware", "subsampled", "valid_rate_definition", "abstract_ordering", "contribution_3",
            "reversal_systematic", "would_select_dpvo", "box2", "fig2_caption", "fig3a_image_rung",
            "discussion_reversal", "conclusion_mostly_dpvo"} <= ids
    sections = " ".join(c.section for c in claims)
    for part in ("Abstract", "Introduction", "contributions", "4.1", "4.2", "4.3", "4.4", "Result box", "Fig. 1",
                 "Fig. 2", "Fig. 3", "Discussion", "Conclusion", "Limitations"):
        assert part in sections, part
    assert {c.type for c in claims} == set(ClaimType)
    assert all(c.check in ledger.CHECKS for c in claims)
    archived = {c.claim_id for c in claims if c.archived_only}
    assert {"margin_rainy", "margin_winter", "margin_evening", "transfer_same_sign"} <= archived
    assert len(ids) == len(claims)


CLAIM = LedgerClaim("x", "4.2", "q", ClaimType.QUALITATIVE, "d", "ordering_changes")


@pytest.mark.parametrize("published, corrected, archived, expected", [
    (True, True, False, ClaimVerdict.HOLDS), (True, False, False, ClaimVerdict.FAILS_CORRECTED),
    (False, True, False, ClaimVerdict.NOT_REPRODUCED), (None, None, False, ClaimVerdict.NOT_VERIFIABLE),
    (True, True, True, ClaimVerdict.ARCHIVED_ONLY), (True, False, True, ClaimVerdict.FAILS_CORRECTED)])
def test_verdict_is_computed_from_the_findings(published, corrected, archived, expected):
    claim = LedgerClaim("x", "4.2", "q", ClaimType.QUALITATIVE, "d", "ordering_changes", archived_only=archived)
    assert ledger.verdict(claim, Finding("a", published), Finding("b", corrected)) is expected


def _table(image_winner: str) -> pd.DataFrame:
    rows = []
    for branch, winner in (("image_space", image_winner), ("geometry_aware", "droid"), ("compound", "droid")):
        for sev in (1, 2, 3):
            for method in ("dpvo", "droid"):
                rows.append({"branch": branch, "method": method, "sequence": "00", "condition": "c", "severity": sev,
                             "status": "OK", "valid": True, "ape_rmse": 1.0 if method == winner else 2.0,
                             "est_path": "x", "run_dir": "r", "alternatives": "[]"})
    return pd.DataFrame(rows).astype({"valid": "boolean"})


def test_ordering_claim_fails_when_the_image_space_winner_flips():
    published, corrected = View("p", _table("dpvo")), View("c", _table("droid"))
    assert ledger.ordering_changes(published).holds is True
    assert ledger.ordering_changes(corrected).holds is False
    assert "image-space droid" in ledger.ordering_changes(corrected).value


def test_degenerate_hook_says_not_assessed_until_a_view_is_given(monkeypatch):
    claims = (CLAIM,)
    monkeypatch.setattr(ledger, "all_claims", lambda: claims)
    published, corrected = View("p", _table("dpvo")), View("c", _table("droid"))
    out = ledger.evaluate_ledger(published, corrected, tex="")
    assert out.loc[0, "survives_degenerate"] == ledger.NOT_ASSESSED
    assert out.loc[0, "verdict"] == ClaimVerdict.FAILS_CORRECTED.value
    with_hook = ledger.evaluate_ledger(published, corrected, degenerate=View("d", _table("dpvo")), tex="")
    assert with_hook.loc[0, "survives_degenerate"] == "yes"


def test_subsampled_claim_is_contradicted_by_the_stamp_audit():
    stamps = pd.DataFrame({"subsampled": [False, False, False], "truncated": [True, False, False]})
    finding = ledger.subsampled(View("p", _table("dpvo"), ledger.Evidence(stamps=stamps)))
    assert finding.holds is False and "0 subsampled, 1 truncated" in finding.value
    assert ledger.subsampled(View("p", _table("dpvo"))).holds is None  # no audit: not decided, never guessed


def test_landing_page_opens_with_findings_from_the_saved_ledger(tmp_path, monkeypatch):
    from analysis import report_build
    from analysis.site.landing import landing_markdown
    claims = (LedgerClaim("abstract_ordering", "Abstract", "q", ClaimType.QUALITATIVE, "d", "ordering_changes"),
              LedgerClaim("box2", "Result box 2", "q2", ClaimType.QUALITATIVE, "d", "box2"))
    monkeypatch.setattr(ledger, "all_claims", lambda: claims)
    table = ledger.evaluate_ledger(View("p", _table("dpvo")), View("c", _table("droid")), tex="")
    assert report_build.ledger_findings(tmp_path) is None
    table.to_csv(tmp_path / report_build.LEDGER_TABLE, index=False)
    findings = report_build.ledger_findings(tmp_path)
    assert "2 fails under the corrected evaluation" in findings and "paper_ledger.html" in findings
    assert "Fidelity changes the preferred tracker" in findings and "image-space droid" in findings
    build = {"renderer_label": "offline", "finished": "now", "command": "x", "inputs": {}}
    _, body, _ = landing_markdown("---\ntitle: T\n---\nIntro.", [], {}, build, findings)
    assert body.index("## Findings") < body.index("## Build") and findings in body


@pytest.fixture(scope="module")
def archive_ledger(shared):
    from analysis.archive.archive_source import open_archive
    return ledger.compute(open_archive(progress=False), shared / "kitti_odometry_poses", workers=2).claims.set_index("claim_id")


def test_the_archive_ledger_states_what_the_issue_found(archive_ledger):
    L = archive_ledger
    assert L.loc["wins_image_space", "reproduced"] == "30/43" and L.loc["wins_image_space", "reproduced_corrected"] == "0/43"
    for claim in ("abstract_ordering", "contribution_3", "reversal_systematic", "would_select_dpvo", "box2",
                  "fig2_caption", "fig3a_image_rung", "discussion_reversal", "conclusion_mostly_dpvo"):
        assert L.loc[claim, "verdict"] == ClaimVerdict.FAILS_CORRECTED.value, claim
    assert "contrast -2.68 m" in L.loc["fig3a_image_rung", "reproduced"]
    assert "contrast +5.92 m, brightness +11.82 m" in L.loc["fig3a_image_rung", "reproduced_corrected"]
    assert L.loc["design_variants", "reproduced"] == "115 = 65 / 35 / 15"
    assert L.loc["fourseasons_sequences", "verdict"] == ClaimVerdict.HOLDS.value
    assert L.loc["executions", "reproduced"] == "362 executed cells, 350 with a trajectory file"
    assert L.loc["subsampled", "reproduced"].startswith("0 subsampled, 3 truncated")
    assert L.loc["subsampled", "verdict"] == ClaimVerdict.NOT_REPRODUCED.value
    assert "15/23 over archived trajectories; 15/35 counting the 12 crashed runs" == L.loc["valid_rate_definition", "reproduced"]
    assert L.loc["hardware", "verdict"] == ClaimVerdict.NOT_VERIFIABLE.value
    for claim in ("margin_rainy", "margin_winter", "margin_evening", "transfer_same_sign"):
        assert L.loc[claim, "verdict"] == ClaimVerdict.ARCHIVED_ONLY.value, claim
    for claim in ("exceeds_100m", "brightness_jpeg", "one_execution"):
        assert L.loc[claim, "verdict"] == ClaimVerdict.HOLDS.value, claim
    assert (L["survives_degenerate"] == ledger.NOT_ASSESSED).all()
    assert L["tex"].notna().all()


def test_numpy_booleans_are_verdicts_too():
    import numpy as np
    claim = LedgerClaim("x", "4.2", "q", ClaimType.QUALITATIVE, "d", "ordering_changes")
    assert ledger.verdict(claim, Finding("a", np.bool_(True)), Finding("b", np.bool_(False))) is ClaimVerdict.FAILS_CORRECTED
    assert Finding("a", pd.NA).holds is None


def test_landing_page_names_the_trackers_that_ran_from_the_sidecars():
    from analysis.site.landing import trackers_markdown

    sidecars = {"fig-live-kitti07-failure": {"notebook": "notebooks/live_study.ipynb",
                                             "executed_notebook": "data/executed/live_study_kitti07.ipynb",
                                             "parameters": {"trackers": ["orbslam3", "flow_vo"]}},
                "fig-failure": {"notebook": "notebooks/paper_figures.ipynb", "parameters": {}}}
    text = trackers_markdown(sidecars)
    assert "`live_study_kitti07`: flow_vo, orbslam3" in text and "paper_figures" not in text
    assert trackers_markdown({}) == "- Trackers: no live page in this build\n"


def test_without_the_papers_source_the_page_lists_no_input_it_did_not_read(tmp_path, monkeypatch):
    """A clone without ../shared has no failure_or_drift.tex: the ledger page once crashed on a None input."""
    from analysis.archive import ledger

    monkeypatch.setenv("FOD_SHARED", str(tmp_path))  # an existing folder without paper/
    assert ledger.tex_path() is None and ledger.tex_inputs() == []
