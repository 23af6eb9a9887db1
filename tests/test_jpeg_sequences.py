"""JPEG sequences pass through the live study's base copy, generation and tracking; a copy is marked only once read."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import pytest
from synthetic_sequence import write_synthetic_sequence

from runners.sequence_io import SequenceError, SequenceLayout, load_sequence

pytestmark = pytest.mark.slow  # real trackers, the whole archive or process kills: outside the fast loop


def jpeg_copy(source_dir: Path, out_dir: Path, n_frames: int | None = None) -> Path:
    """The TUM-layout sequence at ``source_dir`` with its frames re-encoded as .jpg (rgb.txt naming them)."""
    source = load_sequence(source_dir)
    source = source.head(n_frames) if n_frames else source
    lines = []
    for index in range(len(source.frame_paths)):
        name = source.relative_frame_path(index).with_suffix(".jpg")
        (out_dir / name).parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(out_dir / name), source.read_frame(index, "gray"), [cv2.IMWRITE_JPEG_QUALITY, 95])
        lines.append(f"{float(source.timestamps[index])!r} {name.as_posix()}")
    (out_dir / "rgb.txt").write_text("\n".join(lines) + "\n")
    for meta in source.metadata_files:
        if meta.name not in ("rgb.txt", "depth.txt") and meta.is_file():
            target = out_dir / meta.relative_to(source.root)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(meta, target)
    return out_dir


@pytest.fixture
def jpeg_sequences(tmp_path):
    src = write_synthetic_sequence(tmp_path / "png", SequenceLayout.TUM, n_frames=6, width=160, height=120)
    return jpeg_copy(src, tmp_path / "sequences" / "jpeg_walk").parent


def test_base_copy_of_a_jpeg_sequence_lists_the_files_it_wrote(jpeg_sequences, tmp_path):
    from runners.live_study import LivePlan, prepare_base_sequence, study_paths

    plan = LivePlan(sequence="jpeg_walk", n_frames=4, families=(("image_space", "contrast"),), severities=(1,))
    base = prepare_base_sequence(plan, study_paths(plan, tmp_path / "live"), jpeg_sequences, progress=False)
    copy = load_sequence(base)
    assert [p.suffix for p in copy.frame_paths] == [".jpg"] * 4
    assert all(copy.read_frame(i).shape == (120, 160) for i in range(len(copy)))
    assert (base / ".live_base.json").is_file()


def test_a_copy_that_does_not_read_back_is_never_marked_complete(jpeg_sequences, tmp_path, monkeypatch):
    import runners.sequence_io as sequence_io
    from runners.live_study import LivePlan, prepare_base_sequence, study_paths

    real_copy = sequence_io.copy_sequence

    def truncating_copy(sequence, out_dir):
        real_copy(sequence, out_dir)
        frame = Path(out_dir) / sequence.relative_frame_path(1)
        frame.write_bytes(frame.read_bytes()[:200])
        return out_dir

    monkeypatch.setattr(sequence_io, "copy_sequence", truncating_copy)
    plan = LivePlan(sequence="jpeg_walk", n_frames=3, families=(("image_space", "contrast"),), severities=(1,))
    paths = study_paths(plan, tmp_path / "live")
    with pytest.raises(SequenceError, match="truncated JPEG"):
        prepare_base_sequence(plan, paths, jpeg_sequences, progress=False)
    assert not (paths.sequence_root / "jpeg_walk" / ".live_base.json").exists()


def test_live_study_runs_on_a_jpeg_copy_of_the_shared_tum_head(shared, tmp_path):
    from analysis.live.live_results import run_and_evaluate
    from runners.live_study import LivePlan

    sequences = tmp_path / "sequences"
    jpeg_copy(shared / "sequences" / "tum_fr1_xyz_head90", sequences / "tum_fr1_xyz_jpeg", n_frames=8)
    plan = LivePlan(sequence="tum_fr1_xyz_jpeg", n_frames=8, families=(("image_space", "contrast"),),
                    severities=(1,), trackers=("flow_vo",), seeds=(0,), workers=1, timeout_s=120)
    result = run_and_evaluate(plan, tmp_path / "live", sequences_dir=sequences, progress=False)
    table = result["table"]
    assert len(table) == 2 and set(table["run_status"]) == {"OK"}, table[["run_id", "status_message"]]
    variant = load_sequence(result["variants"]["folder"].iloc[0])
    assert variant.intrinsics == load_sequence(result["base"]).intrinsics  # fr1 from its ORB-SLAM2 file
