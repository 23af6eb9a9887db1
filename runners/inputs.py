"""The input catalogue: every input the project reads, where it comes from in public, and what is verified.

It is the one place that knows where inputs come from. Per input: its name, the official public source URL(s)
and the format served there, the download size, what the project takes from it, the sha256 of every file the
project reads (``data/manifests/archive_files.tsv`` for the authors' archive, ``data/manifests/input_files.tsv``
for the others) and what is verified before use. ``runners.config.resolve_input`` decides where an input is
found (argument, environment variable, ``../shared``, cache, fetch); ``runners.fetch`` downloads and verifies.

This module does no network I/O and imports nothing else of the project (``runners.config`` imports it).
Maintainers regenerate ``input_files.tsv`` from a ``shared`` folder with
``python -m runners.inputs --write-manifest ../shared`` when a pin changes.
"""
from __future__ import annotations

import argparse
import csv
import enum
import functools
import hashlib
import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MANIFEST_DIR = Path(__file__).resolve().parent.parent / "data" / "manifests"
ARCHIVE_MANIFEST = MANIFEST_DIR / "archive_files.tsv"
INPUT_MANIFEST = MANIFEST_DIR / "input_files.tsv"
MIRROR_ENV = "FOD_MIRROR"  # one base URL that replaces every catalogue host: <mirror>/<host>/<path>

ARCHIVE_NAME = "master_thesis_vslamlab_robustness-697c33d"
ARCHIVE_REPO = "abhaythomas/master_thesis_vslamlab_robustness"
ARCHIVE_COMMIT = "697c33dc619f4ce1a9fdb01a8cc6156b5332ceef"
ARCHIVE_TARBALL_SHA256 = "8be83da75c30adc3afcfa18d373121faf1e3cbcc74721475146cb3dc8634cbef"
SAMPLES_REPO_FOLDER = "corruption_samples_for_thesis"  # the samples' folder in the authors' repository
KITTI_POSES_REPO = "Huangying-Zhan/kitti-odom-eval"  # the third-party copy ../shared holds (not a source here)
KITTI_POSES_COMMIT = "4b850b0815dcd28edef893ca3422125b04a02397"
ORB_SLAM2_REPO = "raulmur/ORB_SLAM2"
ORB_SLAM2_COMMIT = "f2e6f51cdc8d067655d90a78c06261378e07e8f3"
RAW_URL = "https://raw.githubusercontent.com/{repo}/{commit}/{path}"
KITTI_POSES_ZIP = "https://s3.eu-central-1.amazonaws.com/avg-kitti/data_odometry_poses.zip"
TUM_FR1_XYZ_TGZ = "https://cvg.cit.tum.de/rgbd/dataset/freiburg1/rgbd_dataset_freiburg1_xyz.tgz"
TUM_TOP = "rgbd_dataset_freiburg1_xyz"
TUM_HEAD = "tum_fr1_xyz_head90"
TUM_HEAD_FRAMES = 90
TUM_WHOLE = "tum_fr1_xyz"        # the whole sequence (the long live page on real frames)
TUM_WHOLE_FRAMES = 798           # RGB frames of fr1_xyz (rgb.txt)
TUM_LISTS = ("rgb.txt", "depth.txt")  # the frame lists: trimmed to the head in the head, whole in the whole
# The ORB-SLAM2 camera files the shared TUM head carries (the TUM folder has none): head path -> repository path.
TUM_INTRINSICS = {"intrinsics_from_ORB_SLAM2/Monocular_TUM1.yaml": "Examples/Monocular/TUM1.yaml",
                  "intrinsics_from_ORB_SLAM2/RGB-D_TUM1.yaml": "Examples/RGB-D/TUM1.yaml",
                  "intrinsics_from_ORB_SLAM2/associations_fr1_xyz.txt": "Examples/RGB-D/associations/fr1_xyz.txt"}


class Fetch(str, enum.Enum):
    """How an input is obtained from its public source (``runners.fetch`` has one function per kind)."""

    RAW_FILES = "raw files"   # one HTTP GET per file (GitHub raw URLs at a pinned commit)
    ZIP_MEMBERS = "zip"       # one zip; the listed members are extracted
    TGZ_HEAD = "tgz"          # one .tgz, read as a stream; only the sequence head the pages use is extracted
    TGZ_WHOLE = "tgz whole"   # the same .tgz, every file of its top folder extracted
    NONE = "none"             # no public source small enough: the user provides a folder


@dataclass(frozen=True)
class Source:
    """One official public origin: its URL, the format served there and the bytes a download takes."""

    url: str
    format: str
    size_bytes: int | None  # None: not pinned (``size_note`` says how much)
    size_note: str = ""


@dataclass(frozen=True)
class InputSpec:
    """One input of the catalogue. ``env`` is the key of ``runners.config.ENV_VARS`` that names a local copy;
    ``under_sequences``: the input is ``<sequences>/<name>`` (the argument and $FOD_SEQUENCES name the parent)."""

    name: str
    title: str
    fetch: Fetch
    sources: tuple[Source, ...]
    takes: str
    verified: str
    env: str
    shared_path: str
    cache_path: str
    under_sequences: bool = False
    provide: str = ""  # for Fetch.NONE: the one line saying which folder to provide, in which layout

    @property
    def download_bytes(self) -> int | None:
        """Bytes of the sources whose size is pinned (None: none is)."""
        sizes = [s.size_bytes for s in self.sources if s.size_bytes is not None]
        return sum(sizes) if sizes else None

    def size_text(self) -> str:
        """``448.2 MB + a few kB``: the pinned sizes, then the notes of the sources whose size is not pinned."""
        notes = list(dict.fromkeys(s.size_note for s in self.sources if s.size_bytes is None and s.size_note))
        known = [f"{self.download_bytes / 1e6:.1f} MB"] if self.download_bytes is not None else []
        return " + ".join(known + notes) or "size unknown"


@dataclass(frozen=True)
class FileEntry:
    """A file the project reads: path inside the input's folder, size, sha256, where it comes from (a member of
    the source archive or a raw URL) and, for KITTI poses, the sha256 of the parsed values (``pose_digest``)."""

    path: str
    bytes: int
    sha256: str
    origin: str
    values_sha256: str = ""


def _raw(repo: str, commit: str, path: str) -> str:
    return RAW_URL.format(repo=repo, commit=commit, path=path)


CATALOGUE: dict[str, InputSpec] = {spec.name: spec for spec in (
    InputSpec(
        name="archive", title="the authors' released run archive", fetch=Fetch.RAW_FILES,
        sources=(Source(_raw(ARCHIVE_REPO, ARCHIVE_COMMIT, "<path>"), "raw files (1510 GitHub raw URLs)",
                        221_649_699),),
        takes="the 1510 files of data/manifests/archive_files.tsv: 350 run folders (trajectory, frame list, stdout, "
              "run time), 25 experiment logs, KITTI 00 ground truth, ape_results.zip, the archived metric tables",
        verified="every file's size and sha256 against data/manifests/archive_files.tsv (again at every open)",
        env="archive", shared_path=f"archive/{ARCHIVE_NAME}.tar.xz", cache_path=f"archive/{ARCHIVE_NAME}"),
    InputSpec(
        name="kitti_poses", title="KITTI odometry ground-truth poses 00-10", fetch=Fetch.ZIP_MEMBERS,
        sources=(Source(KITTI_POSES_ZIP, "zip (dataset/poses/NN.txt)", None, "about 4 MB"),),
        takes="dataset/poses/00.txt ... 10.txt (3x4 camera-0 poses per frame; 11-21 have no public ground truth)",
        verified="each of the 11 files: its sha256, or, when the official bytes differ from the pinned copy, its "
                 "parsed poses (row count and every float64 value, pose_digest) against the pinned copy's",
        env="kitti_poses", shared_path="kitti_odometry_poses", cache_path="kitti_odometry_poses"),
    InputSpec(
        name=TUM_HEAD, title="TUM RGB-D fr1_xyz, first 90 RGB frames", fetch=Fetch.TGZ_HEAD,
        sources=(Source(TUM_FR1_XYZ_TGZ, f"tgz (one top folder {TUM_TOP}/)", 448_204_271),
                 *(Source(_raw(ORB_SLAM2_REPO, ORB_SLAM2_COMMIT, p), "raw file", None, "a few kB")
                   for p in TUM_INTRINSICS.values())),
        takes=f"the first {TUM_HEAD_FRAMES} RGB frames, the depth frames before the next RGB frame, rgb.txt and "
              "depth.txt trimmed to them, the full groundtruth.txt and accelerometer.txt; ORB-SLAM2's TUM1 camera "
              "files as intrinsics_from_ORB_SLAM2/",
        verified="every file of the head laid out (frames, trimmed lists, ground truth, camera files): size and sha256",
        env="sequences", shared_path="sequences/tum_fr1_xyz_head90", cache_path="sequences/tum_fr1_xyz_head90",
        under_sequences=True),
    InputSpec(
        name=TUM_WHOLE, title=f"TUM RGB-D fr1_xyz, the whole sequence ({TUM_WHOLE_FRAMES} RGB frames)",
        fetch=Fetch.TGZ_WHOLE,
        sources=(Source(TUM_FR1_XYZ_TGZ, f"tgz (one top folder {TUM_TOP}/)", 448_204_271),
                 *(Source(_raw(ORB_SLAM2_REPO, ORB_SLAM2_COMMIT, p), "raw file", None, "a few kB")
                   for p in TUM_INTRINSICS.values())),
        takes=f"every file of {TUM_TOP}/ (rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt, accelerometer.txt); "
              "ORB-SLAM2's TUM1 camera files as intrinsics_from_ORB_SLAM2/",
        verified=f"every file the head pins, size and sha256 (its {TUM_HEAD_FRAMES} frames and their depth, the ground "
                 "truth, the accelerometer and camera files); rgb.txt and depth.txt: their first rows against the "
                 f"head's pinned lists, {TUM_WHOLE_FRAMES} RGB frames listed, every listed file present (the frames "
                 "after the head are not pinned until a maintainer pins them from a copy with --write-manifest)",
        env="sequences", shared_path=f"sequences/{TUM_WHOLE}", cache_path=f"sequences/{TUM_WHOLE}",
        under_sequences=True),
    InputSpec(
        name="corruption_samples", title="the paper's corruption samples (KITTI 00 frame 0)", fetch=Fetch.RAW_FILES,
        sources=(Source(_raw(ARCHIVE_REPO, ARCHIVE_COMMIT, f"{SAMPLES_REPO_FOLDER}/<path>"),
                        "raw files (46 GitHub raw URLs)", 22_415_765),),
        takes=f"the 46 PNGs of {SAMPLES_REPO_FOLDER}/ (clean and severities 1 and 5 of every condition)",
        verified="every file's size and sha256 against data/manifests/input_files.tsv",
        env="corruption_samples", shared_path="corruption_samples", cache_path="corruption_samples"),
    InputSpec(
        name="kitti_07_head160", title="KITTI odometry 07, first 160 left grayscale frames", fetch=Fetch.NONE,
        sources=(Source("https://s3.eu-central-1.amazonaws.com/avg-kitti/data_odometry_gray.zip",
                        "zip (all 22 sequences)", None, "about 22 GB"),),
        takes="image_0/000000.png ... 000159.png, calib.txt, times.txt, poses/07.txt",
        verified="nothing is fetched (no small official download); a provided folder is read as given",
        env="sequences", shared_path="sequences/kitti_07_head160", cache_path="sequences/kitti_07_head160",
        under_sequences=True,
        provide="provide DIR/kitti_07_head160/ (pass --sequences DIR or set FOD_SEQUENCES=DIR) holding "
                "image_0/000000.png..000159.png, calib.txt and times.txt from KITTI data_odometry_gray.zip / "
                "data_odometry_calib.zip (dataset/sequences/07/) and poses/07.txt from data_odometry_poses.zip"),
)}


def mirrored(url: str) -> str:
    """``url``, or its copy under ``$FOD_MIRROR`` (``<mirror>/<host>/<path>``) when that is set."""
    base = os.environ.get(MIRROR_ENV, "").strip().rstrip("/")
    return f"{base}/{url.split('://', 1)[-1]}" if base else url


def pose_digest(data: bytes) -> str:
    """sha256 of a KITTI pose file's values (float64 rows of 12), independent of number formatting and spacing."""
    values = np.loadtxt(io.BytesIO(data), dtype=np.float64, ndmin=2)
    return hashlib.sha256(f"{values.shape}".encode() + values.astype("<f8").tobytes()).hexdigest()


def _read_tsv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle, delimiter="\t"))


@functools.lru_cache(maxsize=None)
def files(name: str) -> tuple[FileEntry, ...]:
    """Every file the project reads from input ``name``, with its pinned size and sha256 (read once)."""
    spec = CATALOGUE[name]
    if name == "archive":
        return tuple(FileEntry(r["path"], int(r["bytes"]), r["sha256"],
                               _raw(ARCHIVE_REPO, ARCHIVE_COMMIT, r["path"])) for r in _read_tsv(ARCHIVE_MANIFEST))
    if spec.fetch is Fetch.NONE:
        return ()
    pinned = tuple(FileEntry(r["path"], int(r["bytes"]), r["sha256"], r["origin"], r.get("values_sha256") or "")
                   for r in _read_tsv(INPUT_MANIFEST) if r["input"] == name)
    if pinned or name not in PINNED_BY:
        return pinned
    return tuple(e for e in files(PINNED_BY[name]) if e.path not in TUM_LISTS)


# An input without pins of its own is verified by the files another input pins that it holds unchanged: the whole
# TUM sequence by the head's frames, ground truth and camera files (not the head's trimmed lists: ``LIST_CHECKS``).
PINNED_BY = {TUM_WHOLE: TUM_HEAD}


@dataclass(frozen=True)
class Mismatch:
    """A file that is not what the catalogue pins: the message names input, file, expected and found sha256."""

    input: str
    path: str
    expected: str
    found: str
    problem: str = ""  # a check that is not one file's sha256 (a frame list's rows or length), in words

    def message(self) -> str:
        if self.problem:
            return f"{self.input}: {self.path}: {self.problem}"
        return (f"{self.input}: {self.path}: sha256 expected {self.expected}, found {self.found}"
                if self.found else f"{self.input}: {self.path}: missing (expected sha256 {self.expected})")


def check_bytes(name: str, entry: FileEntry, data: bytes) -> tuple[bool, str]:
    """(accepted, note): the sha256 matches, or (KITTI poses) the parsed poses equal the pinned copy's."""
    found = hashlib.sha256(data).hexdigest()
    if found == entry.sha256:
        return True, ""
    if entry.values_sha256:
        try:
            same = pose_digest(data) == entry.values_sha256
        except ValueError:
            same = False
        if same:
            return True, f"{entry.path}: bytes differ from the pinned copy, poses identical"
    return False, found


def _whole_tum_lists(name: str, root: Path) -> list[Mismatch]:
    """The whole sequence's frame lists: each begins with the bytes of the head's pinned list (the head keeps the
    comment lines and the first rows, so it is a byte prefix), rgb.txt lists every frame, every listed file is
    present."""
    problems = []
    head = {e.path: e for e in files(PINNED_BY[name])}
    for list_name in TUM_LISTS:
        path, pinned = root / list_name, head[list_name]
        if not path.is_file():
            problems.append(Mismatch(name, list_name, pinned.sha256, ""))
            continue
        data = path.read_bytes()
        prefix = hashlib.sha256(data[:pinned.bytes]).hexdigest()
        if prefix != pinned.sha256:
            problems.append(Mismatch(name, list_name, pinned.sha256, prefix, problem=(
                f"its first {pinned.bytes} bytes differ from the head's pinned {list_name} (sha256 expected "
                f"{pinned.sha256}, found {prefix})")))
        rows = [line.split() for line in data.decode("utf-8", "replace").splitlines()
                if line.strip() and not line.startswith("#")]
        if list_name == "rgb.txt" and len(rows) != TUM_WHOLE_FRAMES:
            problems.append(Mismatch(name, list_name, "", "", problem=f"lists {len(rows)} frames, expected "
                                                                      f"{TUM_WHOLE_FRAMES}"))
        absent = [row[1] for row in rows if len(row) < 2 or not (root / row[1]).is_file()]
        if absent:
            problems.append(Mismatch(name, absent[0], "", "", problem=f"listed in {list_name} but missing "
                                                                      f"({len(absent)} listed file(s) missing)"))
    return problems


# Checks beyond the pinned files, per input (an input whose files are not all pinned).
LIST_CHECKS = {TUM_WHOLE: _whole_tum_lists}


def verify_folder(name: str, root: Path) -> list[Mismatch]:
    """Check every catalogued file of ``name`` under ``root`` (and its ``LIST_CHECKS``); the list of files that
    are missing or differ."""
    problems = list(LIST_CHECKS[name](name, root)) if name in LIST_CHECKS else []
    for entry in files(name):
        target = root / entry.path
        if not target.is_file():
            problems.append(Mismatch(name, entry.path, entry.sha256, ""))
            continue
        accepted, found = check_bytes(name, entry, target.read_bytes())
        if not accepted:
            problems.append(Mismatch(name, entry.path, entry.sha256, found))
    return problems


def _manifest_rows(shared: Path) -> list[dict[str, str]]:
    """Rows of ``input_files.tsv`` from a ``shared`` folder (the pinned copies)."""
    rows = []
    for name, spec in CATALOGUE.items():
        if name == "archive" or spec.fetch is Fetch.NONE:
            continue
        root = shared / spec.shared_path
        for path in sorted(p for p in root.rglob("*") if p.is_file() and p.name != "SOURCE.txt"):
            rel = path.relative_to(root).as_posix()
            data = path.read_bytes()
            rows.append({"input": name, "path": rel, "bytes": str(len(data)),
                         "sha256": hashlib.sha256(data).hexdigest(), "origin": _origin(name, rel),
                         "values_sha256": pose_digest(data) if name == "kitti_poses" else ""})
    return rows


def _origin(name: str, rel: str) -> str:
    if name == "kitti_poses":
        return f"dataset/poses/{rel}"
    if name == "corruption_samples":
        return _raw(ARCHIVE_REPO, ARCHIVE_COMMIT, f"{SAMPLES_REPO_FOLDER}/{rel}")
    if rel in TUM_INTRINSICS:
        return _raw(ORB_SLAM2_REPO, ORB_SLAM2_COMMIT, TUM_INTRINSICS[rel])
    return f"{TUM_TOP}/{rel}"


def write_manifest(shared: Path, out: Path = INPUT_MANIFEST) -> Path:
    """Write ``input_files.tsv`` from ``shared`` (maintainers, when a pin changes)."""
    rows = _manifest_rows(shared)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), delimiter="\t", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    out.write_text(buffer.getvalue(), encoding="utf-8")
    return out


def catalogue_lines() -> list[str]:
    """One line per input: name, size, source, what is verified (what ``python -m runners.fetch --list`` prints)."""
    return [f"{spec.name}: {spec.title}; {spec.size_text()} from {spec.sources[0].url} ({spec.sources[0].format}); "
            f"verified: {spec.verified}" for spec in CATALOGUE.values()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-manifest", metavar="SHARED", type=Path, help="regenerate input_files.tsv")
    args = parser.parse_args(argv)
    if args.write_manifest:
        print(write_manifest(args.write_manifest))
        return 0
    print("\n".join(catalogue_lines()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
