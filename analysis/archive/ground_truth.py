"""Ground truth per sequence: KITTI 00 and 4Seasons neighborhood 2 from the archive, KITTI 01-10 from the odometry poses."""
from __future__ import annotations

import io
import tempfile
import zipfile
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np
from evo.core import transformations

from analysis.archive.archive_layout import FRAME_LIST_NAME, KITTI_CLEAN_SEQUENCES, Method, RunLocation
from runners.atomic_io import atomic_write_bytes, sha256_bytes, sha256_file
from runners.config import cache_dir
from runners.trajectory_io import TrajectoryFormatError, read_frame_list, read_tum_array

KITTI00_GT_GLOB = "VSLAM-LAB-Evaluation/*/KITTI_3D_CORRUPTED/*/vslamlab_evaluation/00000_gt.tum"
KITTI00_GT_HEADER = ("ts", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
APE_RESULTS_ZIP = "ape_results.zip"
KITTI_POSES_LABEL = "kitti_odometry_poses"
FOURSEASONS_REFERENCE = "neighborhood_2_train"
FOURSEASONS_GT_MEMBER_SUFFIX = f"4SEASONS/{FOURSEASONS_REFERENCE}/groundtruth.txt.tum"


class GroundTruthSource(str, Enum):
    """Where a sequence's ground truth comes from."""

    ARCHIVE_TUM = "archive_tum"  # KITTI 00: the archive's 00000_gt.tum (uncommented header line)
    KITTI_ODOMETRY_POSES = "kitti_odometry_poses"  # KITTI 01-10: NN.txt 3x4 poses + clean runs' frame times
    APE_RESULTS_ZIP = "ape_results_zip"  # 4Seasons neighborhood 2: the TUM file inside ape_results.zip


@dataclass
class GroundTruth:
    """A sequence's ground truth as an ``(n, 8)`` TUM array, with the files it was built from."""

    sequence: str
    source: GroundTruthSource
    data: np.ndarray | None
    files: list[dict] = field(default_factory=list)  # {path, sha256, role}
    path: str = ""  # the file (or container!member) to cite as gt_path
    problem: str = ""  # why ``data`` is None (absent or unreadable input)
    malformed: bool = False  # the input exists but is unreadable (vs. absent)

    @property
    def available(self) -> bool:
        return self.data is not None

    @property
    def fingerprint(self) -> str:
        """Content hash of everything the ground truth was built from (cache key part)."""
        parts = [self.source.value] + sorted(f"{f['path']}={f['sha256']}" for f in self.files)
        return sha256_bytes("\n".join(parts).encode())


def _rel(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def kitti00_ground_truth(archive_root: str | Path) -> GroundTruth:
    """KITTI 00 from the archive's ``00000_gt.tum`` (its header line ``ts tx ty tz qx qy qz qw`` is skipped)."""
    root = Path(archive_root)
    candidates = sorted(root.glob(KITTI00_GT_GLOB))
    if not candidates:
        return GroundTruth("00", GroundTruthSource.ARCHIVE_TUM, None,
                           problem=f"no {KITTI00_GT_GLOB} under {root}")
    path = candidates[0]
    files = [{"path": _rel(path, root), "sha256": sha256_file(path), "role": "ground_truth"}]
    try:
        data = read_tum_array(path, header=KITTI00_GT_HEADER)
    except (TrajectoryFormatError, FileNotFoundError) as exc:
        return GroundTruth("00", GroundTruthSource.ARCHIVE_TUM, None, files, _rel(path, root), str(exc),
                           malformed=isinstance(exc, TrajectoryFormatError))
    return GroundTruth("00", GroundTruthSource.ARCHIVE_TUM, data, files, _rel(path, root))


def kitti_poses_to_tum(poses_3x4: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """KITTI ``(n, 12)`` row-major 3x4 poses + timestamps -> ``(n, 8)`` TUM array (evo's quaternion conversion)."""
    mats = np.zeros((len(poses_3x4), 4, 4))
    mats[:, :3, :] = poses_3x4.reshape(-1, 3, 4)
    mats[:, 3, 3] = 1.0
    quat_wxyz = np.array([transformations.quaternion_from_matrix(m) for m in mats])
    return np.column_stack([stamps, mats[:, :3, 3], np.roll(quat_wxyz, -1, axis=1)])


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Validated KITTI odometry pose file: ``(n, 12)`` finite numbers."""
    path = Path(path)
    rows = []
    for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        tokens = line.split()
        if len(tokens) != 12:
            raise TrajectoryFormatError(path, f"line {no}: {len(tokens)} columns, expected 12 (3x4 pose)")
        rows.append(tokens)
    try:
        data = np.array(rows).astype(float)
    except ValueError:
        raise TrajectoryFormatError(path, "non-numeric value") from None
    if not np.isfinite(data).all():
        raise TrajectoryFormatError(path, "NaN or inf value")
    return data


def kitti_ground_truth(sequence: str, kitti_poses: str | Path | None, frame_lists: list[Path],
                       archive_root: str | Path, *, cache: bool = True) -> GroundTruth:
    """KITTI 01-10: ``<kitti_poses>/NN.txt`` with the frame timestamps of the clean runs' ``rgb_exp.txt``.

    All given frame lists must agree (same count as poses, identical timestamps); otherwise the ground
    truth is unavailable with a message naming the disagreeing file. ``cache``: reuse / store the
    converted array under ``<cache>/ground_truth/<fingerprint>.npy`` (fingerprint = the inputs' sha256).
    """
    root = Path(archive_root)
    src = GroundTruthSource.KITTI_ODOMETRY_POSES
    if kitti_poses is None:
        return GroundTruth(sequence, src, None, problem="no KITTI odometry pose folder given (kitti_poses)")
    pose_path = Path(kitti_poses) / f"{sequence}.txt"
    if not pose_path.is_file():
        return GroundTruth(sequence, src, None, problem=f"{pose_path}: KITTI pose file does not exist")
    label = f"{KITTI_POSES_LABEL}/{pose_path.name}"  # portable name: the folder is an input location
    files = [{"path": label, "sha256": sha256_file(pose_path), "role": "ground_truth"}]
    if not frame_lists:
        return GroundTruth(sequence, src, None, files, label,
                           f"no clean run of KITTI {sequence} has an {FRAME_LIST_NAME} for the frame timestamps")
    files += [{"path": _rel(f, root), "sha256": sha256_file(f), "role": "ground_truth_timestamps"}
              for f in frame_lists]
    truth = GroundTruth(sequence, src, None, files, label)
    cached = _cached_array(truth.fingerprint) if cache else None
    if cached is not None:
        truth.data = cached
        return truth
    try:
        poses = read_kitti_poses(pose_path)
        stamps = None
        for frame_list in frame_lists:
            these = read_frame_list(frame_list)
            if len(these) != len(poses):
                raise TrajectoryFormatError(frame_list, f"{len(these)} frames but {pose_path.name} has "
                                                        f"{len(poses)} poses")
            if stamps is not None and not np.array_equal(stamps, these):
                raise TrajectoryFormatError(frame_list, "frame timestamps differ from the other clean runs'")
            stamps = these
    except (TrajectoryFormatError, FileNotFoundError) as exc:
        truth.problem, truth.malformed = str(exc), isinstance(exc, TrajectoryFormatError)
        return truth
    truth.data = kitti_poses_to_tum(poses, stamps)
    if cache:
        _store_array(truth.fingerprint, truth.data)
    return truth


def _ground_truth_cache() -> Path:
    return cache_dir() / "ground_truth"


def _cache_file(fingerprint: str) -> Path:
    """Cache file of a converted ground truth: keyed by its inputs and by this module's source."""
    code = sha256_bytes(Path(__file__).read_bytes())[:16]
    return _ground_truth_cache() / f"{fingerprint}-{code}.npy"


def _cached_array(fingerprint: str) -> np.ndarray | None:
    """A converted ground truth stored under its inputs' fingerprint, or None (absent or unreadable)."""
    path = _cache_file(fingerprint)
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None


def _store_array(fingerprint: str, data: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, data, allow_pickle=False)
    atomic_write_bytes(_cache_file(fingerprint), buffer.getvalue())


def fourseasons_reference_ground_truth(archive_root: str | Path) -> GroundTruth:
    """4Seasons neighborhood 2: the ground-truth TUM file stored inside ``ape_results.zip``."""
    root = Path(archive_root)
    src = GroundTruthSource.APE_RESULTS_ZIP
    container = root / APE_RESULTS_ZIP
    if not container.is_file():
        return GroundTruth(FOURSEASONS_REFERENCE, src, None, problem=f"{container}: does not exist")
    files = [{"path": APE_RESULTS_ZIP, "sha256": sha256_file(container), "role": "ground_truth_container"}]
    try:
        with zipfile.ZipFile(container) as archive:
            members = [n for n in archive.namelist() if n.endswith(FOURSEASONS_GT_MEMBER_SUFFIX)]
            if len(members) != 1:
                raise TrajectoryFormatError(container, f"expected one member ending {FOURSEASONS_GT_MEMBER_SUFFIX}, "
                                                       f"found {len(members)}")
            payload = archive.read(members[0])
    except zipfile.BadZipFile as exc:
        return GroundTruth(FOURSEASONS_REFERENCE, src, None, files, APE_RESULTS_ZIP, f"{container}: {exc}",
                           malformed=True)
    except TrajectoryFormatError as exc:
        return GroundTruth(FOURSEASONS_REFERENCE, src, None, files, APE_RESULTS_ZIP, str(exc), malformed=True)
    member_path = f"{APE_RESULTS_ZIP}!{members[0]}"
    files.append({"path": member_path, "sha256": sha256_bytes(payload), "role": "ground_truth"})
    # the validated reader works on files; the member is small (0.6 MB)
    with tempfile.TemporaryDirectory() as tmp:
        extracted = Path(tmp) / "groundtruth.txt.tum"
        extracted.write_bytes(payload)
        try:
            data = read_tum_array(extracted)
        except (TrajectoryFormatError, FileNotFoundError) as exc:
            problem = str(exc).replace(str(extracted), member_path)
            return GroundTruth(FOURSEASONS_REFERENCE, src, None, files, member_path, problem,
                               malformed=isinstance(exc, TrajectoryFormatError))
    return GroundTruth(FOURSEASONS_REFERENCE, src, data, files, member_path)


def clean_frame_lists(archive_root: str | Path, locations: dict[str, RunLocation], sequence: str) -> list[Path]:
    """The ``rgb_exp.txt`` of every clean KITTI run of ``sequence`` present in the archive (method order)."""
    root = Path(archive_root)
    found = []
    for method in Method:
        loc = locations.get(f"kitti_clean/{method.value}/{sequence}")
        if loc is not None and loc.run_dir is not None and (root / loc.run_dir / FRAME_LIST_NAME).is_file():
            found.append(root / loc.run_dir / FRAME_LIST_NAME)
    return found


def load_ground_truths(archive_root: str | Path, kitti_poses: str | Path | None,
                       locations: dict[str, RunLocation], *, cache: bool = True) -> dict[str, GroundTruth]:
    """Ground truth for every sequence that has one here (KITTI 00-10, 4Seasons neighborhood 2), by sequence."""
    truths = {"00": kitti00_ground_truth(archive_root),
              FOURSEASONS_REFERENCE: fourseasons_reference_ground_truth(archive_root)}
    for seq in KITTI_CLEAN_SEQUENCES[1:]:
        truths[seq] = kitti_ground_truth(seq, kitti_poses, clean_frame_lists(archive_root, locations, seq),
                                         archive_root, cache=cache)
    return truths


def write_tum(data: np.ndarray) -> bytes:
    """A TUM array as text (full float64 precision), e.g. to hand ground truth to evo's command line."""
    buffer = io.StringIO()
    np.savetxt(buffer, data, fmt="%.17g")
    return buffer.getvalue().encode()
