"""Adapter for DPVO's ``demo.py`` entry point (github.com/princeton-vl/DPVO) as a user installs it.

Install: clone DPVO, create its conda env (``conda env create -f environment.yml``), ``pip install .``,
download ``dpvo.pth`` (``./download_models_and_data.sh``); a CUDA GPU is required. Options: ``root`` (the
checkout holding ``demo.py`` and ``config/default.yaml``), ``python`` (the env's interpreter), ``network``
(``dpvo.pth``), ``stride`` (default 1: every frame), ``config`` (default ``<root>/config/default.yaml``),
``opts`` (list of ``KEY VALUE`` config overrides passed to ``--opts``), ``seed_bootstrap`` (default True),
``version``. Command (in the work folder, where demo.py writes ``saved_trajectories/<name>.txt``)::

    <python> <root>/demo.py --imagedir <staged frames> --calib calib.txt --stride 1 --network dpvo.pth \
        --config <root>/config/default.yaml --name run --save_trajectory

With ``seed_bootstrap`` the same demo.py is run through a two-line bootstrap (``python -c``) that seeds
``random``, ``numpy`` and ``torch`` with the run's seed first, then executes demo.py as ``__main__`` with
these arguments (demo.py itself takes no seed). demo.py stamps poses with the 0-based index of the frames it
was given; the adapter maps index ``t`` to frame ``t * stride`` and that frame's own timestamp.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from runners.adapters.base import AdapterKind, PreparedRun, TrackerAdapter, require_executable, require_file
from runners.adapters.staging import link_frames, write_pinhole_calib_txt
from runners.run_record import TimestampSource
from runners.sequence_io import Sequence

RUN_NAME = "run"
SEED_BOOTSTRAP = (
    "import runpy, sys, random; seed = int(sys.argv[1]); demo = sys.argv[2]; sys.argv = [demo] + sys.argv[3:]; "
    "sys.path.insert(0, __import__('os').path.dirname(demo)); random.seed(seed); "
    "import numpy; numpy.random.seed(seed); import torch; torch.manual_seed(seed); torch.cuda.manual_seed_all(seed); "
    "runpy.run_path(demo, run_name='__main__')"
)


def parse_dpvo_log(text: str) -> dict[str, Any]:
    """DPVO's own signals: the config banner (start) and a CUDA device error."""
    return {"config_printed": "Running with config..." in text,
            "cuda_unavailable": "Found no NVIDIA driver" in text or "CUDA driver initialization failed" in text}


class DpvoAdapter(TrackerAdapter):
    """DPVO (per-frame trajectory)."""

    checkout_option = "root"

    kind = AdapterKind.DPVO
    accepted_options = ("config", "network", "opts", "python", "root", "seed_bootstrap", "stride", "version")

    def _root(self) -> Path:
        return require_file(self.options.get("root"), "DPVO checkout (folder with demo.py)", "root")

    def check_installation(self) -> None:
        root = self._root()
        require_file(root / "demo.py", "DPVO demo.py", "root")
        require_file(self.options.get("network"), "DPVO weights dpvo.pth", "network")
        require_file(self.options.get("config") or root / "config" / "default.yaml", "DPVO config", "config")
        require_executable(self.options.get("python") or "python", "DPVO environment's Python", "python")


    def prepare(self, sequence: Sequence, work_dir: Path, seed: int) -> PreparedRun:
        root = self._root()
        demo = require_file(root / "demo.py", "DPVO demo.py", "root")
        network = require_file(self.options.get("network"), "DPVO weights dpvo.pth", "network")
        config = require_file(self.options.get("config") or root / "config" / "default.yaml", "DPVO config", "config")
        python = self.options.get("python") or "python"
        stride = int(self.options.get("stride", 1))
        images = work_dir / "images"
        link_frames(sequence, images)
        calib = write_pinhole_calib_txt(sequence.intrinsics, work_dir / "calib.txt")
        args = ["--imagedir", str(images), "--calib", str(calib), "--stride", str(stride), "--network", str(network),
                "--config", str(config), "--name", RUN_NAME, "--save_trajectory"]
        opts = [str(value) for value in self.options.get("opts", [])]
        if opts:
            args += ["--opts", *opts]
        seeded = bool(self.options.get("seed_bootstrap", True))
        command = ([python, "-c", SEED_BOOTSTRAP, str(int(seed)), str(demo), *args] if seeded
                   else [python, str(demo), *args])
        times = np.asarray(sequence.timestamps, dtype=np.float64)[::stride]
        parameters = {"stride": stride, "opts": opts, "config_file": str(config), "seed": int(seed),
                      "seed_applied": seeded}
        return PreparedRun(command=command, cwd=work_dir,
                           raw_trajectory=work_dir / "saved_trajectories" / f"{RUN_NAME}.txt",
                           timestamp_source=TimestampSource.FRAME_INDEX, frame_times=times, parameters=parameters,
                           keep_files=[calib])

    def parse_log(self, text: str) -> dict[str, Any]:
        return {**super().parse_log(text), **parse_dpvo_log(text)}
