"""Pages that share a study folder keep their own run tables: the coherence page's smaller grid, evaluated in the
live-study page's folder, must not replace the table the trust page reads (it did, and ORB-SLAM3 vanished)."""
from __future__ import annotations

import pandas as pd
import pytest
from test_live_records import _similar_copy
from test_repeats import _commit

from runners.run_paths import RunKey


@pytest.fixture()
def study(tmp_path):
    from analysis.live.live_records import ground_truth_of
    from runners.live_study import LivePlan, study_paths
    from runners.synthetic_scene import SceneConfig, write_sequence

    scene = {"width": 64, "height": 48, "n_frames": 20, "seed": 1}
    plan = LivePlan.from_parameters(sequence="synthetic_courtyard", scene=scene,
                                    families=[["image_space", "gaussian_noise"]], trackers=("flow_vo", "orbslam3"))
    paths = study_paths(plan, tmp_path)
    base = write_sequence(paths.sequence_root / plan.sequence,
                          SceneConfig(**scene, n_boxes=4, supersample=1), progress=False)
    truth = ground_truth_of(plan.sequence, base)
    keys = [RunKey(plan.sequence, "none", 0, tracker, 0) for tracker in ("flow_vo", "orbslam3")]
    for key in keys:
        _commit(paths.runs, key, _similar_copy(truth.data, 0.5), str(base))
    return plan, tmp_path, {key.tracker: key.run_id for key in keys}


def test_a_second_page_writes_its_own_table_beside_the_live_study_page(study):
    from analysis.live.live_results import COHERENCE_PAGE, evaluate_live_study
    from analysis.live.trust_report import studies_table
    from runners.live_study import study_paths

    plan, root, run_ids = study
    evaluate_live_study(plan, root, workers=1, progress=False, run_ids=set(run_ids.values()))
    evaluate_live_study(plan, root, workers=1, progress=False, run_ids={run_ids["flow_vo"]}, page=COHERENCE_PAGE)
    own, other = study_paths(plan, root), study_paths(plan, root, COHERENCE_PAGE)
    assert own.run_table != other.run_table and own.runs == other.runs  # one set of records, two tables
    assert sorted(pd.read_csv(own.run_table)["method"]) == ["flow_vo", "orbslam3"]  # the live study's grid kept
    assert list(pd.read_csv(other.run_table)["method"]) == ["flow_vo"]
    found = studies_table([{"sequence": plan.sequence, "scene": dict(plan.scene)}], root)
    assert found["found"].all() and found["run_table"].iloc[0] == str(own.run_table)  # what the trust page reads


def test_a_page_name_cannot_leave_the_study_folder(study):
    from runners.live_study import study_paths

    plan, root, _ = study
    with pytest.raises(ValueError):
        study_paths(plan, root, "../elsewhere")
