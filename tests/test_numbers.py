"""The claims table: agreement rules, and every published claim reproduced from the archive's run table."""
from __future__ import annotations

import math

import pytest

from analysis.archive import numbers
from analysis.archive.published_values import PUBLISHED, ClaimKind, PublishedValue, published_by_id


def test_published_ids_are_unique_and_every_claim_has_a_reproduction_key():
    ids = [p.claim_id for p in PUBLISHED]
    assert len(ids) == len(set(ids))
    assert {"wins_image_space", "rho_droid_fog", "margin_evening", "orb_valid_compound"} <= set(ids)


@pytest.mark.parametrize("kind, published, decimals, reproduced, expected", [
    (ClaimKind.NUMBER, 8.2, 1, 8.174569, True),
    (ClaimKind.NUMBER, 8.2, 1, 8.26, False),
    (ClaimKind.NUMBER, -0.10, 2, -0.1, True),
    (ClaimKind.NUMBER, 17.96, 2, 17.964763, True),
    (ClaimKind.NUMBER, 17.96, 2, 17.9651, False),
    (ClaimKind.FRACTION, "30/43", 0, "30/43", True),
    (ClaimKind.FRACTION, "30/43", 0, "29/43", False),
    (ClaimKind.LABEL, "a, b, c", 0, "c, a, b", True),
    (ClaimKind.LABEL, "a, b", 0, "a", False),
    (ClaimKind.FLAG, True, 0, False, False),
    (ClaimKind.COUNT, 25, 0, 25, True),
])
def test_agreement_at_published_precision(kind, published, decimals, reproduced, expected):
    value = PublishedValue("x", "s", "statement", kind, published, decimals)
    assert numbers.agrees(value, reproduced) is expected


def test_missing_reproduction_is_not_computable_not_a_disagreement():
    value = published_by_id()["rho_dpvo_fog"]
    assert numbers.agrees(value, math.nan) is None
    table = numbers.claims_table({})
    assert table["agrees"].isna().all() and (table["reproduced"] == "not computable").all()


def test_result_boxes_are_generated_from_values():
    values = {"wins_image_space": "3/7", "wins_geometry_aware": "1/2", "wins_compound": "2/2",
              "reversal_compound": "", "clean_valid_orb": "11/11", "clean_valid_dpvo": "11/11",
              "clean_valid_droid": "10/11"}
    boxes = numbers.result_boxes(values)
    assert len(boxes) == 5
    assert "DPVO has lower APE in 3/7 paired image-space settings" in boxes[1]
    assert boxes[0].startswith("Not all systems return")
    assert "do not mostly favor DPVO" in boxes[4] and "do not both mostly favor DROID-SLAM" in boxes[4]


@pytest.fixture(scope="module")
def run_table(shared):
    from analysis.archive.archive_source import open_archive
    from analysis.archive.run_table import build_run_table
    return build_run_table(open_archive(progress=False), shared / "kitti_odometry_poses", progress=False)


@pytest.mark.slow
def test_every_published_claim_is_reproduced_from_the_recomputed_run_table(run_table):
    reproduced = numbers.reproduce_values(run_table, "ape_rmse")
    claims = numbers.claims_table(reproduced)
    disagreeing = claims[claims["agrees"] != True]  # noqa: E712 - None (not computable) must fail too
    assert disagreeing.empty, disagreeing[["claim_id", "published", "reproduced"]].to_string()
    # the reproduction rests on evo recomputation, not on the archive's own numbers
    kitti = run_table[run_table["group"].str.startswith("kitti") & (run_table["status"] == "OK")]
    assert (kitti["metric_source"] == "recomputed").all()
    boxes = numbers.result_boxes(reproduced)
    assert "DPVO has lower APE in 30/43 paired image-space settings" in boxes[1]
    assert "fog+contrast s5" in boxes[1]


@pytest.mark.slow
def test_archived_metrics_give_the_same_claims(run_table):
    """The archive's summary.csv values lead to the same table: the recomputation changes no claim."""
    table = run_table.assign(ape_rmse=run_table["archived_ape"].where(run_table["archived_ape"].notna(),
                                                                      run_table["ape_rmse"]))
    claims = numbers.claims_table(numbers.reproduce_values(table, "ape_rmse"))
    assert claims["agrees"].eq(True).all()


def test_survival_verdicts_and_sentences():
    before = numbers.claims_table({"wins_image_space": "30/43", "rho_dpvo_fog": 0.9})
    after = numbers.claims_table({"wins_image_space": "2/43", "rho_dpvo_fog": 0.9})
    compared = numbers.compare_claims({"as_published": before, "corrected": after})
    verdicts = numbers.survival(compared, "as_published", "corrected").set_index("claim_id")
    assert verdicts.loc["wins_image_space", "verdict"] == "does not survive"
    assert verdicts.loc["rho_dpvo_fog", "verdict"] == "survives"
    assert verdicts.loc["margin_evening", "verdict"] == "not computable"
    sentences = numbers.survival_sentences(verdicts.reset_index(), "as_published", "corrected")
    assert any("published 30/43, reproduced as published 30/43, after correction 2/43" in s for s in sentences)
