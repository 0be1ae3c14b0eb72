"""``srm reproduce``: the main job. Identify, generate data, train, then every tracking experiment.

A stage is reused when DIR already holds its outputs from the same inputs (the parameters'
digest, the profile, the seed, and the upstream stage's inputs), as recorded in
``DIR/manifest.json``; ``--force`` reruns everything. The manifest carries a ``content_sha256``
over the rest of it: an edited or damaged one is refused rather than trusted.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from srm.experiments import files
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.progress import header, snapshot, summary
from srm.twin.atomic import FileCheck, atomic_write_json, seal_json
from srm.twin.params import SRMParams

STAGE_OUTPUTS = {
    "identify": (files.IDENTIFICATION, files.FIG_LOOP),
    "train": (files.TRAINING, *(f"{files.ESTIMATORS_DIR}/{band}.pt" for band in files.BANDS)),
}


def stage_key(name: str, inputs: dict[str, Any]) -> str:
    blob = json.dumps({"stage": name, **inputs}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    """DIR/manifest.json, atomically, with its content digest."""
    atomic_write_json(out / files.MANIFEST, seal_json(manifest))


def load_manifest(out: Path) -> dict[str, Any]:
    """DIR/manifest.json ({} when absent), refused when changed since written or malformed."""
    path = out / files.MANIFEST
    if not path.exists():
        return {}
    check = FileCheck(path, f"rerun with `srm reproduce --force --out {out}`")
    manifest = check.read_sealed()
    for name in STAGE_OUTPUTS:
        if name in manifest:
            entry = check.mapping(manifest[name], name, ("key",))
            check.string(entry["key"], f"{name}.key")
    if "timings" in manifest:
        for k, v in check.mapping(manifest["timings"], "timings").items():
            check.number(v, f"timings.{k}", lo=0.0)
    return manifest


def reusable(out: Path, manifest: dict[str, Any], name: str, key: str) -> bool:
    return manifest.get(name, {}).get("key") == key and all(
        (out / f).exists() for f in STAGE_OUTPUTS[name]
    )


def run_reproduce(
    params: SRMParams,
    out: Path,
    *,
    quick: bool,
    seed: int,
    force: bool = False,
) -> dict[str, Any]:
    from srm.experiments.identify import run_identification
    from srm.experiments.track import run_tracking
    from srm.experiments.train import run_training

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {} if force else load_manifest(out)
    base = {"params": params.digest(), "quick": quick, "seed": seed}
    timings: dict[str, float] = {}

    key = stage_key("identify", base)
    t0 = time.perf_counter()
    if reusable(out, manifest, "identify", key):
        header(f"identify: reusing {out / files.IDENTIFICATION} (same parameters, profile, seed)")
    else:
        # Forget the old entry first: a stage that fails half way must not look reusable.
        manifest.pop("identify", None)
        manifest.pop("train", None)
        write_manifest(out, manifest)
        run_identification(params, out, quick=quick, seed=seed)
        manifest["identify"] = {"key": key}
        write_manifest(out, manifest)
    timings["identify_s"] = time.perf_counter() - t0

    key = stage_key("train", {**base, "upstream": manifest["identify"]["key"]})
    t0 = time.perf_counter()
    if reusable(out, manifest, "train", key):
        header(f"train: reusing {out / files.ESTIMATORS_DIR} (same inputs as its identification)")
    else:
        manifest.pop("train", None)
        write_manifest(out, manifest)
        run_training(params, out, identification=out / files.IDENTIFICATION, quick=quick, seed=seed)
        manifest["train"] = {"key": key}
        write_manifest(out, manifest)
    timings["train_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    results = run_tracking(params, out, quick=quick, seed=seed)
    timings["track_s"] = time.perf_counter() - t0
    manifest["timings"] = timings
    write_manifest(out, manifest)
    return results


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument("--force", action="store_true", help="rerun every stage")


def run(args: argparse.Namespace) -> int:
    from srm.experiments import identify, track, train

    t0 = time.perf_counter()
    params = load_common_params(args)
    out = Path(args.out)
    before = snapshot(out)
    results = run_reproduce(params, out, quick=args.quick, seed=args.seed, force=args.force)
    report = json.loads((out / files.TRAINING).read_text())
    summary(
        "reproduce",
        out,
        before,
        elapsed=time.perf_counter() - t0,
        headlines=[
            *identify.headlines(out),
            *train.headlines(report),
            *track.headlines(results),
            f"the tables beside the paper's: {out / files.RESULTS_MD}",
        ],
    )
    return 0
