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


def test_valid_learned_geometry_aware_runs_on_kitti00_are_degenerate(table):
    rows = table[(table["branch"] == "geometry_aware") & (table["method"] == "dpvo") & table["valid"].fillna(False)]
    assert len(rows) > 0 and (rows["verdict"] == RunVerdict.DEGENERATE.value).all()
    assert rows["ape_ratio"].between(0.5, 1.0).all()  # 117-190 m against ~194 m of no information
    orb = table[(table["branch"] == "geometry_aware") & (table["method"] == "orb") & table["valid"].fillna(False)]
    assert (orb["verdict"] == RunVerdict.TRACKED.value).all()
    assert set(table.loc[table["valid"].eq(False).fillna(False), "verdict"]) == {RunVerdict.FAILED.value}


def test_set_aside_recomputes_the_claims(table):
    comparison = set_aside_comparison(table)
    wins = comparison.wins.set_index("branch")
    assert wins.loc["geometry_aware", "n_paired"] > 0 and np.isnan(wins.loc["geometry_aware", "n_paired_informative"])
    rates = comparison.rates.set_index(["branch", "method"])
    assert (rates["n_informative"] <= rates["n_valid"]).all()
    assert INFORMATIVE_ONLY in comparison.claims and len(comparison.claims) > 30
    findings = set_aside_findings(comparison)
    assert findings[0].startswith(f"{int(comparison.summary['n_degenerate'].sum())} of ")
