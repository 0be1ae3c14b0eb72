"""``srm reproduce``: the main job. Identify, generate data, train, then every tracking experiment.

A stage is reused when DIR already holds its outputs from the same inputs (the parameters'
digest, the profile, the seed, and the upstream stage's inputs), as recorded in
``DIR/manifest.json``; ``--force`` reruns everything.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from srm.experiments import files
from srm.experiments.cli import add_common
from srm.twin.atomic import atomic_write_json
from srm.twin.params import SRMParams, load_params

STAGE_OUTPUTS = {
    "identify": (files.IDENTIFICATION, files.FIG_LOOP),
    "train": (files.TRAINING, *(f"{files.ESTIMATORS_DIR}/{band}.pt" for band in files.BANDS)),
}


def stage_key(name: str, inputs: dict[str, Any]) -> str:
    blob = json.dumps({"stage": name, **inputs}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def load_manifest(out: Path) -> dict[str, Any]:
    path = out / files.MANIFEST
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return {}  # a broken manifest only means nothing is reused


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
        print(f"identify: reusing {out / files.IDENTIFICATION}")
    else:
        # Forget the old entry first: a stage that fails half way must not look reusable.
        manifest.pop("identify", None)
        manifest.pop("train", None)
        atomic_write_json(out / files.MANIFEST, manifest)
        run_identification(params, out, quick=quick, seed=seed)
        manifest["identify"] = {"key": key}
        atomic_write_json(out / files.MANIFEST, manifest)
    timings["identify_s"] = time.perf_counter() - t0

    key = stage_key("train", {**base, "upstream": manifest["identify"]["key"]})
    t0 = time.perf_counter()
    if reusable(out, manifest, "train", key):
        print(f"train: reusing {out / 'estimators'}")
    else:
        manifest.pop("train", None)
        atomic_write_json(out / files.MANIFEST, manifest)
        run_training(params, out, identification=out / files.IDENTIFICATION, quick=quick, seed=seed)
        manifest["train"] = {"key": key}
        atomic_write_json(out / files.MANIFEST, manifest)
    timings["train_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    results = run_tracking(params, out, quick=quick, seed=seed)
    timings["track_s"] = time.perf_counter() - t0
    manifest["timings"] = timings
    atomic_write_json(out / files.MANIFEST, manifest)
    return results


def configure(parser: argparse.ArgumentParser) -> None:
    add_common(parser)
    parser.add_argument("--force", action="store_true", help="rerun every stage")


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    params = load_params(args.params)
    run_reproduce(
        params,
        Path(args.out),
        quick=args.quick,
        seed=args.seed,
        force=args.force,
    )
    print(f"srm reproduce: done in {time.perf_counter() - t0:.0f} s; see {args.out}/results.md")
    return 0
