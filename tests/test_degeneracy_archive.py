"""On the authors' archive: the no-information APE of KITTI 00, degenerate valid runs, conclusions re-checked."""
from __future__ import annotations

import numpy as np
import pytest

from analysis.archive.set_aside import INFORMATIVE_ONLY, set_aside_comparison, set_aside_findings
from analysis.core.degeneracy import RunVerdict

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


@pytest.fixture(scope="module")
def table(shared):
    from analysis.archive.archive_source import open_archive
    from analysis.archive.run_table import build_run_table

    return build_run_table(open_archive(progress=False), shared / "kitti_odometry_poses", workers=2, progress=False)


def test_kitti00_no_information_ape_is_the_ground_truths_spread(table, shared):
    poses = np.loadtxt(shared / "kitti_odometry_poses" / "00.txt").reshape(-1, 3, 4)[:, :, 3]
    expected = np.sqrt(np.mean(np.sum((poses - poses.mean(axis=0)) ** 2, axis=1)))  # ~194 m
    full = table[(table["sequence"] == "00") & (table["branch"] == "clean") & (table["coverage"] == 1.0)]
    assert len(full) and np.allclose(full["ape_noinfo"], expected, rtol=1e-9)
    assert 190 < expected < 200


def test_the_verdicts_of_the_clean_kitti_runs(table):
    """Measured in the archive: the learned trackers keep KITTI 00's route with heavy drift (the 0.5 line called
    them degenerate); ORB-SLAM2 tracks it; ORB-SLAM2's known failure on the KITTI 01 highway is degenerate."""
    clean = table[table["group"] == "kitti_clean"].set_index(["sequence", "method"])
    assert clean.loc[("00", "orb"), "verdict"] == RunVerdict.TRACKED.value
    for method in ("dpvo", "droid"):
        assert clean.loc[("00", method), "verdict"] == RunVerdict.DRIFTED.value
        assert clean.loc[("00", method), "ape_ratio"] >= 0.5  # what the former fixed line set aside
    assert clean.loc[("01", "orb"), "verdict"] == RunVerdict.DEGENERATE.value
    assert clean[["null_q01", "null_trivial_min", "null_share"]].notna().all().all()
    assert set(table.loc[table["valid"].eq(False).fillna(False), "verdict"]) == {RunVerdict.FAILED.value}


def test_set_aside_recomputes_the_claims(table):
    comparison = set_aside_comparison(table)
    rates = comparison.rates.set_index(["branch", "method"])
    assert (rates["n_informative"] <= rates["n_valid"]).all()
    wins = comparison.wins.set_index("branch")
    assert (wins["n_paired_informative"].fillna(0) <= wins["n_paired"]).all()
    assert INFORMATIVE_ONLY in comparison.claims and len(comparison.claims) > 30
    findings = set_aside_findings(comparison)
    assert findings[0].startswith(f"{int(comparison.summary['n_degenerate'].sum())} of ")
