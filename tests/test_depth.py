"""Depth providers on real TUM and KITTI data: dataset depth, plane-sweep accuracy, learned hook, on-disk cache."""
from __future__ import annotations

import numpy as np
import pytest

from runners.corruptions.depth import (
    CachedDepth,
    DatasetDepth,
    DepthProvider,
    LearnedMonocularDepth,
    MissingDepthError,
    MissingWeightsError,
    PlaneSweepDepth,
    depth_errors,
    frame_poses,
)
from runners.sequence_io import load_sequence

TUM_SWEEP = dict(depth_min_m=0.3, depth_max_m=10.0)  # an indoor depth range for the TUM desk scene
TUM_FRAMES = (20, 50)


@pytest.fixture(scope="module")
def tum(shared):
    return load_sequence(shared / "sequences" / "tum_fr1_xyz_head90")


@pytest.fixture(scope="module")
def kitti(shared):
    return load_sequence(shared / "sequences" / "kitti_07_head160")


def test_providers_satisfy_the_protocol(tmp_path):
    for provider in (DatasetDepth(), PlaneSweepDepth(), LearnedMonocularDepth(tmp_path / "absent.pt"),
                     CachedDepth(DatasetDepth(), tmp_path)):
        assert isinstance(provider, DepthProvider) and isinstance(provider.name, str)


def test_dataset_depth_is_metric_and_associated_by_timestamp(tum):
    depth = DatasetDepth().depth(tum, 10)
    assert depth.dtype == np.float32 and depth.shape == (tum.intrinsics.height, tum.intrinsics.width)
    assert 0.4 < np.nanmedian(depth) < 3.0  # a desk seen from ~1 m
    depth_stamp = float(tum.depth_paths[10].stem)
    assert abs(depth_stamp - tum.timestamps[10]) <= 0.02


def test_dataset_depth_missing_names_the_frame(kitti):
    with pytest.raises(MissingDepthError, match=r"kitti_07_head160.*frame 3 .*000003\.png"):
        DatasetDepth().depth(kitti, 3)


def test_frame_poses_follow_ground_truth(tum, kitti):
    poses = frame_poses(kitti)
    assert poses.shape == (len(kitti), 4, 4)
    assert np.allclose(poses, np.asarray(kitti.groundtruth().poses_se3))
    tum_poses = frame_poses(tum)
    assert not np.isnan(tum_poses).any()
    gt = tum.groundtruth()
    nearest = np.argmin(np.abs(gt.timestamps - tum.timestamps[30]))
    assert np.linalg.norm(tum_poses[30, :3, 3] - gt.positions_xyz[nearest]) < 0.01  # mocap at 100 Hz
    assert np.allclose(tum_poses[30, :3, :3] @ tum_poses[30, :3, :3].T, np.eye(3), atol=1e-9)


def test_plane_sweep_accuracy_against_tum_depth(tum):
    """AbsRel / delta<1.25 of the plane sweep (TUM ground-truth poses) against the Kinect depth; loose bounds."""
    sweep, truth = PlaneSweepDepth(**TUM_SWEEP), DatasetDepth()
    rows = []
    for index in TUM_FRAMES:
        estimate = sweep.depth(tum, index)
        assert estimate.dtype == np.float32 and estimate.shape == (tum.intrinsics.height, tum.intrinsics.width)
        errors = depth_errors(estimate, truth.depth(tum, index))
        rows.append(errors)
        print(f"plane sweep TUM frame {index}: AbsRel {errors['abs_rel']:.3f}  delta<1.25 {errors['delta_1.25']:.3f}"
              f"  RMSE {errors['rmse_m']:.3f} m  coverage {errors['coverage']:.3f}")
    assert np.mean([r["abs_rel"] for r in rows]) < 0.2
    assert np.mean([r["delta_1.25"] for r in rows]) > 0.8
    assert min(r["coverage"] for r in rows) > 0.1


def test_plane_sweep_on_kitti_gives_street_scale_depth(kitti):
    depth = PlaneSweepDepth().depth(kitti, 50)
    valid = np.isfinite(depth)
    print(f"plane sweep KITTI 07 frame 50: coverage {valid.mean():.3f}, median {np.nanmedian(depth):.1f} m")
    assert valid.mean() > 0.3
    assert 4.0 < np.nanmedian(depth) < 40.0
    road, horizon = depth[330:, 450:750], depth[170:200, 450:750]  # lower centre (road ahead) vs horizon rows
    assert np.nanmedian(road) < np.nanmedian(horizon)


def test_plane_sweep_without_baseline_or_poses_raises(kitti):
    lazy = PlaneSweepDepth(min_baseline_m=1000.0)
    with pytest.raises(MissingDepthError, match="frame 10 .*baseline"):
        lazy.depth(kitti, 10)


def test_cache_hits_on_second_call_and_keys_by_parameters(tum, tmp_path):
    cached = CachedDepth(PlaneSweepDepth(**TUM_SWEEP), tmp_path)
    first = cached.depth(tum, 20)
    second = cached.depth(tum, 20)
    assert (cached.misses, cached.hits) == (1, 1)
    assert np.array_equal(first, second, equal_nan=True)
    path = cached.path(tum, 20)
    assert path.is_file() and path.parent.parent.name == tum.name and path.name.startswith("000020-src")
    assert path.parent.name.startswith("plane_sweep-") and (path.parent / "provider.json").is_file()
    assert not list(path.parent.glob("*.tmp"))
    other = CachedDepth(PlaneSweepDepth(**TUM_SWEEP, planes=32), tmp_path)
    assert other.path(tum, 20).parent != path.parent
    assert CachedDepth(DatasetDepth(), tmp_path).parameters() == DatasetDepth().parameters()


def test_cache_of_a_shortened_sequence_never_reuses_depth_from_missing_frames(tum, tmp_path):
    cached = CachedDepth(PlaneSweepDepth(**TUM_SWEEP), tmp_path)
    head = tum.head(22)
    last = len(head) - 1
    sweep = cached.provider
    assert max(sweep.neighbours(sweep._poses_of(tum), last)) >= len(head)  # full sequence: a later frame is used
    assert cached.path(head, last) != cached.path(tum, last)
    assert cached.path(head, 5) == cached.path(tum, 5)  # same sources, same cache file


def test_learned_depth_refuses_absent_weights(tum, tmp_path):
    absent = tmp_path / "no_such_model.pt"
    with pytest.raises(MissingWeightsError, match="no_such_model.pt.*does not exist"):
        LearnedMonocularDepth(absent).depth(tum, 0)
    with pytest.raises(MissingWeightsError):
        LearnedMonocularDepth(None).parameters()


@pytest.mark.filterwarnings("ignore:`torch.jit.*deprecated:DeprecationWarning")
def test_learned_depth_runs_a_user_model(tum, tmp_path):
    torch = pytest.importorskip("torch")

    class MeanBrightnessInverseDepth(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return 0.5 + x.mean(dim=1, keepdim=True)  # a real (if naive) per-pixel inverse-depth map

    weights = tmp_path / "model.pt"  # TorchScript: torch.export (.pt2, also accepted) takes ~20 s to trace on CPU
    torch.jit.save(torch.jit.script(MeanBrightnessInverseDepth()), str(weights))
    provider = LearnedMonocularDepth(weights, output="inverse_depth", scale=2.0, input_size=(96, 128),
                                     imagenet_normalise=False)
    depth = provider.depth(tum, 5)
    assert depth.shape == (tum.intrinsics.height, tum.intrinsics.width) and depth.dtype == np.float32
    assert np.nanmin(depth) >= 2.0 / 1.5 - 1e-3 and np.nanmax(depth) <= 2.0 / 0.5 + 1e-3
    assert len(provider.parameters()["weights_sha256"]) == 64


def test_depth_errors_on_known_values():
    truth = np.array([[1.0, 2.0], [4.0, np.nan]])
    estimate = np.array([[1.1, 2.0], [np.nan, 3.0]])
    errors = depth_errors(estimate, truth)
    assert errors["pixels"] == 2 and errors["coverage"] == pytest.approx(2 / 3)
    assert errors["abs_rel"] == pytest.approx(0.05) and errors["delta_1.25"] == 1.0
