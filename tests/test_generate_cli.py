"""``python -m runners.corruptions.generate`` is a real command line that generates variants."""
from __future__ import annotations

import json
import os
import subprocess
import sys

from synthetic_sequence import write_synthetic_sequence

from runners.config import PROJECT_ROOT
from runners.sequence_io import SequenceLayout, load_sequence


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(PROJECT_ROOT)}
    return subprocess.run([sys.executable, "-m", "runners.corruptions.generate", *args], capture_output=True,
                          text=True, env=env, cwd=PROJECT_ROOT, timeout=300)


def test_help_documents_the_options():
    done = _cli("--help")
    assert done.returncode == 0
    for option in ("--families", "--severities", "--seeds", "--n-frames", "--temporal", "sequence", "out"):
        assert option in done.stdout


def test_generates_every_family_severity_and_seed(tmp_path):
    source = write_synthetic_sequence(tmp_path / "walk", SequenceLayout.VSLAMLAB, n_frames=5, rgb=True)
    done = _cli(str(source), str(tmp_path / "out"), "--families", "contrast", "image_space/gaussian_noise",
                "--severities", "1", "3", "--seeds", "0", "1", "--n-frames", "4", "--quiet")
    assert done.returncode == 0, done.stderr
    folders = [line.split("\t")[2] for line in done.stdout.splitlines()]
    assert len(folders) == 8 and len(set(folders)) == 8
    for folder in folders:
        manifest = json.loads(open(os.path.join(folder, "manifest.json")).read())
        assert manifest["complete"] and manifest["frames"] == 4
        assert len(load_sequence(folder)) == 4
    again = _cli(str(source), str(tmp_path / "out"), "--families", "contrast", "--severities", "1", "--n-frames", "4",
                 "--quiet")
    assert again.stdout.startswith("reused")


def test_bad_input_exits_two_naming_the_problem(tmp_path):
    done = _cli(str(tmp_path / "absent"), str(tmp_path / "out"))
    assert done.returncode == 2 and "absent: sequence folder not found" in done.stderr
    source = write_synthetic_sequence(tmp_path / "walk", SequenceLayout.VSLAMLAB, n_frames=3)
    done = _cli(str(source), str(tmp_path / "out"), "--families", "sparkle")
    assert done.returncode == 2 and "sparkle" in done.stderr
