"""A run's identity: everything that changes its result, stored in ``run.json`` and compared on resume.

The run key (sequence, variant, tracker name, seed) says where a run lives; the identity says what made it:
the tracker's name, adapter kind, options (its ``config`` included) as canonical JSON, the tracker's code
version, the seed, the limits and the input digest. Resume policy (docs/inputs_and_faults.md):

- a record whose input digest differs from the folder's current one (a regenerated variant) is re-run, and the
  new record replaces it atomically (``runners.sweep.inputs_changed``);
- limits are compared by their effect: a record that finished within both the old and the new limits stands; one
  killed at its limit (TIMEOUT, KILLED_MEMORY) under other limits is re-run and replaced (its result was the
  limit's); one that finished but used more time or memory than the new limits allow is refused (below);
- a record made under any other identity (another option, ``config``, tracker kind or version, seed) is
  never reported as the new spec's result and never overwritten: the sweep refuses that entry (summary status
  ``runners.vocabulary.SweepOutcome.IDENTITY_CHANGED``, the message names each field that differs) and exits
  non-zero. Give the changed tracker its own name (its own run key) or another runs root to run it. A caller
  that owns its runs root (the live studies) may name identity fields whose change supersedes the record
  instead (``superseded``: a new tracker version re-runs and replaces the old version's record).

Records written before identities were stored get theirs from the fields they always had (``tracker``,
``parameters.seed``, ``limits``, ``inputs``).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Collection, Mapping

# Fields of an input digest that identify the input itself (not where it lies on disk).
INPUT_IDENTITY_FIELDS = ("frame_manifest_sha256", "frame_content_sha256", "metadata_sha256", "variant_sha256")
# Identity fields compared on resume (input and limits are compared on their own: see above).
VERSION_FIELD = "tracker_version"
COMPARED_FIELDS = ("tracker", "kind", "options", VERSION_FIELD, "seed")
# Identity fields whose change supersedes a record in a runs root its caller owns (the live studies, data/live): a
# tracker's new version must replace the old version's records there, not leave those runs missing (``superseded``).
OWNED_ROOT_SUPERSEDES = (VERSION_FIELD,)
LIMIT_STATUSES = ("TIMEOUT", "KILLED_MEMORY")  # runners.vocabulary.RunnerStatus values decided by a limit


def canonical(value: Any) -> Any:
    """``value`` as JSON would read it back (paths as strings, tuples as lists, keys sorted when dumped)."""
    return json.loads(json.dumps(value, sort_keys=True, default=lambda v: str(v) if isinstance(v, Path) else repr(v)))


def run_identity(name: str, kind: str, options: Mapping[str, Any], tracker_version: str | None, seed: int,
                 limits: Mapping[str, Any], inputs: Mapping[str, Any] | None) -> dict[str, Any]:
    """The identity of one run as stored in ``run.json`` (``identity``), with its ``sha256`` of canonical JSON."""
    identity = {"tracker": name, "kind": str(kind), "options": canonical(dict(options)),
                "tracker_version": tracker_version, "seed": int(seed), "limits": canonical(dict(limits)),
                "input": {field: (inputs or {}).get(field) for field in INPUT_IDENTITY_FIELDS}}
    identity["sha256"] = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
    return identity


def recorded_identity(record) -> dict[str, Any]:
    """A record's identity: its stored one, else the one its older fields imply."""
    stored = getattr(record, "identity", None)
    if stored:
        return stored
    tracker = record.tracker or {}
    return run_identity(tracker.get("name", record.key.tracker), tracker.get("adapter", ""), tracker.get("options") or {},
                        tracker.get("version"), (record.parameters or {}).get("seed", record.key.seed),
                        record.limits or {}, record.inputs)


def limits_verdict(record, limits: Mapping[str, Any]) -> str | None:
    """How a record's limits compare with ``limits`` (``RunLimits.as_dict()``): None (its result stands),
    ``"rerun"`` (killed at another limit), or the difference that makes it another run's result."""
    recorded = canonical(dict(record.limits or {}))
    current = canonical(dict(limits))
    if {k: recorded.get(k) for k in ("timeout_s", "memory_limit_bytes")} == \
            {k: current.get(k) for k in ("timeout_s", "memory_limit_bytes")}:
        return None
    if getattr(record.status, "value", record.status) in LIMIT_STATUSES:
        return "rerun"
    timeout, memory = current.get("timeout_s"), current.get("memory_limit_bytes")
    if timeout is not None and (record.wall_time_s is None or record.wall_time_s > timeout):
        return f"limits: it ran {record.wall_time_s} s, the new timeout_s is {timeout}"
    if memory is not None and (record.peak_rss_bytes is None or record.peak_rss_bytes > memory):
        return f"limits: it peaked at {record.peak_rss_bytes} bytes, the new memory limit is {memory}"
    return None


def identity_changes(record, tracker, seed: int, limits: Mapping[str, Any], version: str | None) -> list[str]:
    """What differs between ``record``'s identity and the one ``tracker`` (a ``TrackerSpec``) with ``seed`` and
    ``limits`` gives now (input left out: an input change re-runs); ``["rerun"]`` when only its limits did and
    it was killed at one."""
    differences = identity_differences(recorded_identity(record), _current_identity(tracker, seed, limits, version))
    verdict = limits_verdict(record, limits)
    if verdict == "rerun":
        return differences or ["rerun"]
    return differences + ([verdict] if verdict else [])


def superseded(record, tracker, seed: int, limits: Mapping[str, Any], version: str | None,
               fields: Collection[str]) -> bool:
    """Whether ``record`` differs from the identity ``tracker`` gives now only in ``fields`` (and not in its limits'
    effect): a study that owns its runs root passes ``OWNED_ROOT_SUPERSEDES``, so that a record written by an older
    tracker version is re-run and replaced by the new version's record instead of being refused for ever (a warm
    re-build after a tracker change would otherwise keep those runs missing). Never mixed: each record is one
    version's, and the summary of that run is the new record's."""
    if not fields or limits_verdict(record, limits) is not None:
        return False
    changed = set(_changed_fields(recorded_identity(record), _current_identity(tracker, seed, limits, version)))
    return bool(changed) and changed <= set(fields)


def _current_identity(tracker, seed: int, limits: Mapping[str, Any], version: str | None) -> dict[str, Any]:
    """The identity ``tracker`` (a ``TrackerSpec``) with ``seed`` and ``limits`` gives now (input left out)."""
    options = {k: str(v) if isinstance(v, Path) else v for k, v in tracker.options.items()}
    return run_identity(tracker.name, tracker.kind.value, options, version, seed, limits, None)


def _changed_fields(recorded: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    return [field for field in COMPARED_FIELDS if canonical(recorded.get(field)) != canonical(current.get(field))]


def identity_differences(recorded: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """``field: recorded -> current`` for each compared field that differs (empty: the same identity)."""
    return [f"{field}: {json.dumps(recorded.get(field), sort_keys=True)} -> {json.dumps(current.get(field), sort_keys=True)}"
            for field in _changed_fields(recorded, current)]
