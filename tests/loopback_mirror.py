"""A loopback mirror of the catalogue's public sources, for the fetch tests (no internet).

``build_mirror`` lays out, under ``<root>/<host>/<path>``, what each official source serves, in its official
format, built from the files in ``../shared`` so the bytes the project verifies are the real ones: the
archive's raw files (extracted from the shared tarball), the samples' raw files, the KITTI poses zip
(``dataset/poses/NN.txt``), the TUM fr1_xyz ``.tgz`` (one top folder, plus one RGB and one depth frame after
the head so the trimming is exercised) and ORB-SLAM2's camera files. ``MirrorServer`` serves it from
``http.server`` on 127.0.0.1 (an ephemeral port, in a thread) with HTTP Range and injectable faults.
"""
from __future__ import annotations

import http.server
import io
import shutil
import tarfile
import threading
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

from runners import inputs

HANG_LIMIT_S = 20.0  # a hanging response never outlives this (the server thread stays bounded)
EXTRA_RGB = ("1305031105.175304", "rgb/1305031105.175304.png")  # after the 90-frame head: must not be taken
EXTRA_DEPTH = ("1305031105.194330", "depth/1305031105.194330.png")


def mirror_path(root: Path, url: str) -> Path:
    parts = urlsplit(url)
    return root / parts.netloc / parts.path.lstrip("/")


def poses_zip(shared: Path, changes: dict[str, bytes] | None = None) -> bytes:
    """The official poses zip's layout (``dataset/poses/NN.txt``) from the shared copies."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for path in sorted((shared / "kitti_odometry_poses").glob("*.txt")):
            data = (changes or {}).get(path.name, path.read_bytes())
            archive.writestr(f"dataset/poses/{path.name}", data)
    return buffer.getvalue()


def _add(tar: tarfile.TarFile, name: str, data: bytes) -> None:
    info = tarfile.TarInfo(name)
    info.size = len(data)
    tar.addfile(info, io.BytesIO(data))


def tum_tgz(shared: Path) -> bytes:
    """``rgbd_dataset_freiburg1_xyz.tgz`` as TUM serves it (one top folder), from the shared head."""
    head = shared / "sequences" / "tum_fr1_xyz_head90"
    top = inputs.TUM_TOP
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz", compresslevel=1) as tar:
        rgb = (head / "rgb.txt").read_bytes() + f"{EXTRA_RGB[0]} {EXTRA_RGB[1]}\n".encode()
        depth = (head / "depth.txt").read_bytes() + f"{EXTRA_DEPTH[0]} {EXTRA_DEPTH[1]}\n".encode()
        for name, data in (("rgb.txt", rgb), ("depth.txt", depth)):
            _add(tar, f"{top}/{name}", data)
        for folder in ("rgb", "depth"):
            for path in sorted((head / folder).glob("*.png")):
                _add(tar, f"{top}/{folder}/{path.name}", path.read_bytes())
        last_rgb = sorted((head / "rgb").glob("*.png"))[-1].read_bytes()
        last_depth = sorted((head / "depth").glob("*.png"))[-1].read_bytes()
        _add(tar, f"{top}/{EXTRA_RGB[1]}", last_rgb)
        _add(tar, f"{top}/{EXTRA_DEPTH[1]}", last_depth)
        for name in ("groundtruth.txt", "accelerometer.txt"):
            _add(tar, f"{top}/{name}", (head / name).read_bytes())
    return buffer.getvalue()


def build_mirror(root: Path, shared: Path, *, archive: bool = True) -> Path:
    """Lay out every fetchable source under ``root`` (the archive's 1510 raw files only with ``archive``)."""
    spec = inputs.CATALOGUE
    zip_path = mirror_path(root, spec["kitti_poses"].sources[0].url)
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    zip_path.write_bytes(poses_zip(shared))
    tgz_path = mirror_path(root, spec["tum_fr1_xyz_head90"].sources[0].url)
    tgz_path.parent.mkdir(parents=True, exist_ok=True)
    tgz_path.write_bytes(tum_tgz(shared))
    head = shared / "sequences" / "tum_fr1_xyz_head90"
    for entry in inputs.files("tum_fr1_xyz_head90"):
        if entry.origin.startswith("http"):
            target = mirror_path(root, entry.origin)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(head / entry.path, target)
    for entry in inputs.files("corruption_samples"):
        target = mirror_path(root, entry.origin)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shared / "corruption_samples" / entry.path, target)
    if archive:
        raw_root = mirror_path(root, inputs.RAW_URL.format(repo=inputs.ARCHIVE_REPO, commit=inputs.ARCHIVE_COMMIT,
                                                           path=""))
        with tarfile.open(shared / "archive" / f"{inputs.ARCHIVE_NAME}.tar.xz", "r:xz") as tar:
            tar.extractall(root / "_extract", filter="data")
        for path in sorted((root / "_extract" / inputs.ARCHIVE_NAME).rglob("*")):
            if path.is_file():
                target = raw_root / path.relative_to(root / "_extract" / inputs.ARCHIVE_NAME)
                target.parent.mkdir(parents=True, exist_ok=True)
                path.replace(target)
        shutil.rmtree(root / "_extract")
    return root


@dataclass
class Faults:
    """What the server does wrong, by URL path suffix: 404, hang, serve slowly, or serve other bytes."""

    missing: set[str] = field(default_factory=set)
    hang: set[str] = field(default_factory=set)
    slow_bytes_per_s: dict[str, int] = field(default_factory=dict)
    replace: dict[str, bytes] = field(default_factory=dict)

    @staticmethod
    def hit(keys, path: str) -> str | None:
        """The first fault key that ``path`` ends with (None: no fault for it)."""
        return next((key for key in keys if path.endswith(key)), None)


class _Handler(http.server.BaseHTTPRequestHandler):
    server: "MirrorServer._Server"

    def log_message(self, *args) -> None:
        pass

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        mirror = self.server.mirror
        mirror.requests.append((self.path, self.headers.get("Range")))
        faults = mirror.faults
        if faults.hit(faults.hang, self.path):
            mirror.stop.wait(HANG_LIMIT_S)
            return
        key = faults.hit(faults.replace, self.path)
        data = faults.replace[key] if key else None
        if data is None:
            target = mirror.root / self.path.lstrip("/")
            if faults.hit(faults.missing, self.path) or not target.is_file():
                self.send_error(404, "Not Found")
                return
            data = target.read_bytes()
        start = 0
        ranged = self.headers.get("Range", "")
        if ranged.startswith("bytes=") and ranged.endswith("-"):
            start = int(ranged[len("bytes="):-1])
            if start >= len(data):
                self.send_error(416, "Range Not Satisfiable")
                return
            self.send_response(206)
            self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
        else:
            self.send_response(200)
        self.send_header("Content-Length", str(len(data) - start))
        self.end_headers()
        key = faults.hit(faults.slow_bytes_per_s, self.path)
        rate = faults.slow_bytes_per_s[key] if key else 0
        step = max(1, rate // 20 if rate else len(data))
        try:
            for offset in range(start, len(data), step):
                self.wfile.write(data[offset:offset + step])
                if rate:
                    self.wfile.flush()
                    if mirror.stop.wait(step / rate):
                        return
        except (BrokenPipeError, ConnectionResetError):
            pass


class MirrorServer:
    """``http.server`` on 127.0.0.1 (ephemeral port) serving a mirror folder, in a daemon thread."""

    class _Server(http.server.ThreadingHTTPServer):
        daemon_threads = True
        mirror: "MirrorServer"

    def __init__(self, root: Path, faults: Faults | None = None) -> None:
        self.root = root
        self.faults = faults or Faults()
        self.requests: list[tuple[str, str | None]] = []
        self.stop = threading.Event()
        self._server = self._Server(("127.0.0.1", 0), _Handler)
        self._server.mirror = self
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._server.server_port}"

    def __enter__(self) -> "MirrorServer":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=5)


def timed(fn, *args, **kwargs):
    started = time.monotonic()
    result = fn(*args, **kwargs)
    return result, time.monotonic() - started


def measure(shared: Path) -> list[str]:
    """Cold fetch of every fetchable input from a loopback mirror into an empty cache: seconds and bytes each.

    ``python -m tests.loopback_mirror`` prints it (docs/inputs.md quotes the numbers)."""
    import os
    import tempfile

    from runners.fetch import fetch_input

    lines = []
    with tempfile.TemporaryDirectory() as folder:
        root, seconds = timed(build_mirror, Path(folder) / "mirror", shared)
        lines.append(f"mirror built from {shared} in {seconds:.1f} s")
        with MirrorServer(root) as server:
            os.environ[inputs.MIRROR_ENV] = server.url
            for name, spec in inputs.CATALOGUE.items():
                if spec.fetch is inputs.Fetch.NONE or name in inputs.PINNED_BY:
                    continue  # the mirror's .tgz holds the head and one frame more, not the whole sequence
                served = len(server.requests)
                path, seconds = timed(fetch_input, name, Path(folder) / "cache", progress=False)
                size = sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
                lines.append(f"{name}: {seconds:.1f} s cold, {len(server.requests) - served} request(s), "
                             f"{size / 1e6:.1f} MB verified into {path.relative_to(folder)}")
    return lines


def serve(shared: Path, folder: Path) -> None:
    """Build the mirror in ``folder`` and serve it until interrupted, printing its URL (for a manual fresh clone)."""
    root = folder if (folder / "raw.githubusercontent.com").is_dir() else build_mirror(folder, shared)
    with MirrorServer(root) as server:
        print(f"FOD_MIRROR={server.url}", flush=True)
        try:
            server.stop.wait()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="loopback mirror of the catalogue's sources, built from ../shared")
    parser.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[2] / "shared")
    parser.add_argument("--serve", type=Path, metavar="FOLDER", help="build the mirror there and serve it")
    args = parser.parse_args()
    if args.serve:
        serve(args.shared, args.serve)
    else:
        print("\n".join(measure(args.shared)))
