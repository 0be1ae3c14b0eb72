"""The reuse of a pipeline's stages: a stage's key (a digest of its inputs) and the manifest that
records the key each stage's outputs were made from, sealed with its content digest (an edited
or damaged manifest is refused, not trusted). ``srm reproduce`` and ``srm reproduce --dof 2``."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from srm.experiments.progress import header
from srm.twin.atomic import FileCheck, atomic_write_json, seal_json


def stage_key(name: str, inputs: dict[str, Any]) -> str:
    """16 hex digits of sha256 over the stage's name and inputs (canonical JSON)."""
    blob = json.dumps({"stage": name, **inputs}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def write_manifest(path: Path, manifest: dict[str, Any]) -> None:
    """The manifest at ``path``, atomically, with its content digest."""
    atomic_write_json(path, seal_json(manifest))


def load_manifest(path: Path, stages: dict[str, tuple[str, ...]], remedy: str) -> dict[str, Any]:
    """The manifest at ``path`` ({} when absent) with an entry per stage of ``stages`` it names,
    refused (naming ``remedy``) when changed since written or malformed."""
    if not path.exists():
        return {}
    check = FileCheck(path, remedy)
    manifest = check.read_sealed()
    for name in stages:
        if name in manifest:
            entry = check.mapping(manifest[name], name, ("key",))
            check.string(entry["key"], f"{name}.key")
    if "timings" in manifest:
        for k, v in check.mapping(manifest["timings"], "timings").items():
            check.number(v, f"timings.{k}", lo=0.0)
    return manifest


def reusable(
    out: Path, manifest: dict[str, Any], stages: dict[str, tuple[str, ...]], name: str, key: str
) -> bool:
    """Whether stage ``name``'s outputs (``stages[name]``, under ``out``) exist and were made
    from the inputs of ``key``."""
    return manifest.get(name, {}).get("key") == key and all(
        (out / f).exists() for f in stages[name]
    )


def run_stage(
    out: Path,
    path: Path,
    manifest: dict[str, Any],
    stages: dict[str, tuple[str, ...]],
    name: str,
    key: str,
    run: Callable[[], Any],
    *,
    reused: str,
    downstream: Sequence[str] = (),
) -> None:
    """Stage ``name``: reused (printing ``reused``) when ``reusable``, else run. Its entry and
    those of the ``downstream`` stages are forgotten in the manifest at ``path`` before it runs,
    so a stage that fails half way never looks reusable; its ``key`` is recorded once it is done."""
    if reusable(out, manifest, stages, name, key):
        header(reused)
        return
    for stage_name in (name, *downstream):
        manifest.pop(stage_name, None)
    write_manifest(path, manifest)
    run()
    manifest[name] = {"key": key}
    write_manifest(path, manifest)
