"""Manifests: what a stage read, with which parameters and code, and what it wrote.

Each stage writes ``data/<study>/manifests/<stage>.json`` after it succeeds::

    {"stage", "study", "key", "inputs": {path: sha256}, "parameters": {...},
     "version": <package version>, "code_version": <sha256 of its import closure>,
     "outputs": {path: sha256}}

``key`` is the sha256 of the canonical JSON of inputs, parameters, version and code version.
A stage is *up to date* when its stored key equals the key computed now and every output it
wrote still exists with the recorded sha256; otherwise it re-runs (a truncated or deleted
result heals on the next run). Paths are relative to the project root.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from .. import __version__, paths
from ..errors import BoresightError
from ..study import Study
from .graph import Stage
from .hashing import HashCache, code_version, resolved


def canon(obj) -> str:
    return json.dumps(obj, sort_keys=True, ensure_ascii=False, default=str)


def stage_key(inputs: dict, params, code: str) -> str:
    return hashlib.sha256(
        canon(
            {"inputs": inputs, "parameters": params, "version": __version__, "code_version": code}
        ).encode()
    ).hexdigest()


def rel(p: Path) -> str:
    """Path relative to the project root (as given when outside it)."""
    real, root = str(resolved(p)), str(resolved(paths.root()))
    if os.sep == "/":  # both resolved: relative_to is the prefix rule (no Path objects)
        if real.startswith(root.rstrip("/") + "/"):
            return real[len(root.rstrip("/")) + 1 :]
        return "." if real == root else str(p)
    try:
        return Path(real).relative_to(root).as_posix()
    except ValueError:
        return str(p)


def manifest_path(study: str, stage: str) -> Path:
    return paths.data_dir(study) / "manifests" / f"{stage.replace(':', '-')}.json"


def read_manifest(study: str, stage: str) -> dict | None:
    try:
        with open(manifest_path(study, stage), encoding="utf-8") as f:
            man = json.load(f)
        return man if isinstance(man, dict) else None
    except (OSError, ValueError):
        return None


def check_stage(st: Study, stage: Stage, cache: HashCache) -> tuple[bool, str, dict]:
    """(up to date?, reason, hashed inputs) for a stage, from its manifest."""
    if stage.problem:
        return False, stage.problem, {}
    try:
        files = stage.inputs()
    except BoresightError as e:
        return False, f"inputs not ready ({e.message})", {}
    inputs = {}
    for p in files:
        got = cache.sha_if_exists(os.fspath(p))
        if got is None:
            if p in stage.optional:
                inputs[rel(p)] = "absent"
                continue
            return False, f"input missing: {rel(p)}", {}
        inputs[rel(p)] = got
    code = code_version(stage.code)
    key = stage_key(inputs, stage.params, code)
    man = read_manifest(st.name, stage.name)
    if man is None:
        return False, "never run", inputs
    if man.get("key") != key:
        why = []
        if man.get("inputs") != inputs:
            old = man.get("inputs") or {}
            changed = sorted(k for k in set(inputs) | set(old) if inputs.get(k) != old.get(k))
            first = changed[0] if changed else "?"
            more = f" and {len(changed) - 1} more" if len(changed) > 1 else ""
            why.append(f"inputs changed ({first}{more})")
        if canon(man.get("parameters")) != canon(stage.params):
            why.append("parameters changed")
        if man.get("code_version") != code:
            why.append("code changed")
        if man.get("version") != __version__:
            why.append("package version changed")
        return False, "; ".join(why) or "changed", inputs
    for o in stage.outputs():
        if not Path(o).exists():
            return False, f"output missing: {rel(o)}", inputs
    outs = man.get("outputs")
    if not isinstance(outs, dict):
        return False, "manifest without output hashes", inputs
    root = os.fspath(paths.root())
    for o, sha in sorted(outs.items()):
        got = cache.sha_if_exists(os.path.join(root, o))
        if got is None:
            return False, f"output missing: {o}", inputs
        if got != sha:
            return False, f"output changed: {o}", inputs
    return True, "up to date", inputs


def write_manifest(st: Study, stage: Stage, cache: HashCache, written: set[Path]) -> None:
    """The manifest of a stage that succeeded: its inputs as hashed now, and the sha256 of
    every file it wrote (``written``) and of its expected outputs."""
    from ..store import write_json

    files = stage.inputs()
    inputs = {rel(p): cache.sha(p) if Path(p).exists() else "absent" for p in files}
    code = code_version(stage.code)
    outs: dict[str, str] = {}
    expected = []
    for o in stage.outputs():
        o = Path(o)
        expected += sorted(f for f in o.rglob("*") if f.is_file()) if o.is_dir() else [o]
    root = paths.root()
    for p in sorted(set(written) | set(expected)):
        p = Path(p)
        # the runner's own bookkeeping (the study lock, whose text names the process, and
        # the hash cache) is a dot-file and not an output of any stage
        if p.is_file() and resolved(p).is_relative_to(root) and not p.name.startswith("."):
            outs[rel(p)] = cache.sha(p)
    write_json(
        manifest_path(st.name, stage.name),
        {
            "stage": stage.name,
            "study": st.name,
            "key": stage_key(inputs, stage.params, code),
            "inputs": inputs,
            "parameters": stage.params,
            "version": __version__,
            "code_version": code,
            "outputs": outs,
        },
    )
