"""The Dask executor: a sweep on a ``distributed.LocalCluster`` writes the same records and resumes."""
from __future__ import annotations

import distributed
import pytest
from fake_trackers import EMBEDDED_FAKE, write_kitti_sequence, write_script

from runners.adapters import RunLimits, TrackerSpec
from runners.run_paths import iter_complete_runs
from runners.run_record import load_run_record
from runners.sweep import ExecutorKind, Variant, build_grid, run_sweep
from runners.vocabulary import RunnerStatus


def test_dask_local_cluster_runs_grid_and_skips_finished(tmp_path):
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    script = write_script(tmp_path / "fake.py", EMBEDDED_FAKE)
    trackers = [TrackerSpec("fake", "embedded", {"script": str(script)}),
                TrackerSpec("crashy", "embedded", {"script": str(script), "config": {"mode": "crash"}})]
    grid = build_grid([Variant(seq, "tiny")], trackers, [0, 1])
    cluster_options = {"n_workers": 1, "threads_per_worker": 2, "processes": False, "dashboard_address": None}
    with distributed.LocalCluster(**cluster_options) as cluster, distributed.Client(cluster) as client:
        table = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.DASK, dask_client=client,
                          limits=RunLimits(timeout_s=30), progress=False)
        assert table.set_index("run_id")["status"].to_dict() == {
            f"seq=tiny/corruption=none/severity=0/tracker={t}/seed={s}": status
            for t, status in (("crashy", "CRASH"), ("fake", "OK")) for s in (0, 1)}
        again = run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.DASK, dask_client=client, progress=False)
        assert set(again["action"]) == {"skipped"}
    records = [load_run_record(folder) for _, folder in iter_complete_runs(tmp_path / "runs")]
    assert sorted(r.status for r in records) == [RunnerStatus.CRASH] * 2 + [RunnerStatus.OK] * 2


def test_dask_executor_without_client_or_address_is_a_clear_error(tmp_path):
    seq = write_kitti_sequence(tmp_path / "seq", n_frames=4)
    grid = build_grid([Variant(seq, "tiny")], [TrackerSpec("fake", "embedded", {"script": "x.py"})], [0])
    with pytest.raises(ValueError, match="dask_address must be a scheduler address"):
        run_sweep(grid, tmp_path / "runs", executor=ExecutorKind.DASK, progress=False)
