"""``srm reproduce``: the main job. Identify, generate data, train, then every tracking experiment.

A stage is reused when DIR already holds its outputs from the same inputs (the parameters'
digest, the profile, the seed, and the upstream stage's inputs), as recorded in
``DIR/manifest.json``; ``--force`` reruns everything. The manifest carries a ``content_sha256``
over the rest of it: an edited or damaged one is refused rather than trusted.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from srm.experiments import files, stages
from srm.experiments.cli import add_common, load_common_params
from srm.experiments.progress import snapshot, summary
from srm.experiments.stages import stage_key
from srm.twin.params import SRMParams

STAGE_OUTPUTS = {
    "identify": (files.IDENTIFICATION, files.FIG_LOOP),
    "train": (files.TRAINING, *(f"{files.ESTIMATORS_DIR}/{band}.pt" for band in files.BANDS)),
}


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    """DIR/manifest.json, atomically, with its content digest."""
    stages.write_manifest(out / files.MANIFEST, manifest)


def load_manifest(out: Path) -> dict[str, Any]:
    """DIR/manifest.json ({} when absent), refused when changed since written or malformed."""
    remedy = f"rerun with `srm reproduce --force --out {out}`"
    return stages.load_manifest(out / files.MANIFEST, STAGE_OUTPUTS, remedy)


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

    path = out / files.MANIFEST
    key = stage_key("identify", base)
    t0 = time.perf_counter()
    stages.run_stage(
        out,
        path,
        manifest,
        STAGE_OUTPUTS,
        "identify",
        key,
        lambda: run_identification(params, out, quick=quick, seed=seed),
        reused=f"identify: reusing {out / files.IDENTIFICATION} (same parameters, profile, seed)",
        downstream=("train",),
    )
    timings["identify_s"] = time.perf_counter() - t0

    key = stage_key("train", {**base, "upstream": manifest["identify"]["key"]})
    t0 = time.perf_counter()
    stages.run_stage(
        out,
        path,
        manifest,
        STAGE_OUTPUTS,
        "train",
        key,
        lambda: run_training(
            params, out, identification=out / files.IDENTIFICATION, quick=quick, seed=seed
        ),
        reused=f"train: reusing {out / files.ESTIMATORS_DIR} (same inputs as its identification)",
    )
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
    parser.add_argument(
        "--dof",
        type=int,
        choices=(1, 2),
        default=1,
        help="1: the paper's planar pipeline (default); 2: the same about two bending axes on "
        "the 2-DoF twin (identification, data, networks, tracking of circles and figure-eights)",
    )


def run(args: argparse.Namespace) -> int:
    from srm.experiments import identify, track, train

    if args.dof == 2:
        from srm.experiments import reproduce2d

        return reproduce2d.run(args)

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
