"""The install is sha256-checked (issue 14, item 6): every pin of environment.lock carries its hash, every
direct dependency is pinned, and setup_env.sh installs with --require-hashes."""
from __future__ import annotations

import re

from runners.config import PROJECT_ROOT

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\]+)")
_HASH = re.compile(r"--hash=sha256:([0-9a-f]{64})\b")


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _entries() -> dict[str, tuple[str, list[str]]]:
    """name -> (version, hashes), joining the backslash-continued lines of each requirement."""
    text = (PROJECT_ROOT / "environment.lock").read_text()
    logical = re.sub(r"\\\n", " ", text).splitlines()
    entries = {}
    for line in logical:
        match = _PIN.match(line.strip())
        if match:
            entries[_canonical(match.group(1))] = (match.group(2), _HASH.findall(line))
    return entries


def test_every_pin_has_a_sha256():
    entries = _entries()
    assert len(entries) > 50
    unhashed = [name for name, (_, hashes) in entries.items() if not hashes]
    assert unhashed == []


def test_every_direct_dependency_is_pinned_with_its_requested_version():
    entries = _entries()
    for line in (PROJECT_ROOT / "requirements.in").read_text().splitlines():
        requirement = line.split("#", 1)[0].strip()
        if not requirement:
            continue
        name = _canonical(re.split(r"[\[=<>!~ ]", requirement, maxsplit=1)[0])
        assert name in entries, f"{name} of requirements.in is not in environment.lock"
        if "==" in requirement:  # an exact request; the lock may add a local label (torch's +cpu)
            assert entries[name][0].split("+")[0] == requirement.split("==")[1].strip()
    assert entries["pyorbslam3"][0] == "0.1.1" and entries["torch"][0] == "2.13.0+cpu"


def test_setup_installs_with_require_hashes():
    script = (PROJECT_ROOT / "scripts" / "setup_env.sh").read_text()
    installs = [line for line in script.splitlines() if "pip install" in line and "environment.lock" in line]
    assert installs and all("--require-hashes" in line for line in installs)
