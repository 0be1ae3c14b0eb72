"""The file contract of ``srm --out DIR``: every path a job writes, and the only loaders of what
one job hands the next (``identification.json``, the estimator checkpoints).

A loader refuses a file made from other parameters (its params digest differs) and names the job
that makes a fresh one; it never repairs or completes an old file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from srm.control.estimators import Estimator, LearnedEstimator
from srm.learn.targets import BranchCentre
from srm.sysid.plant import PlantModel
from srm.twin.params import SRMParams

IDENTIFICATION = "identification.json"  # srm identify
FIG_LOOP = "fig2_hysteresis_loop.png"  # srm identify
TRAINING = "training.json"  # srm train
DATA_DIR = "data"  # srm train: data/<band>.npz + .json
ESTIMATORS_DIR = "estimators"  # srm train: estimators/<band>.pt + <band>_loss.png
RESULTS_JSON = "results.json"  # srm track
RESULTS_MD = "results.md"  # srm track
RECORDING = "recording.rrd"  # srm track, srm record
MANIFEST = "manifest.json"  # srm reproduce
BANDS = ("low_omega", "high_omega")


def checkpoint_path(out_dir: str | Path, band: str) -> Path:
    """DIR/estimators/<band>.pt."""
    return Path(out_dir) / ESTIMATORS_DIR / f"{band}.pt"


def _refuse_other_params(path: Path, digest: Any, params: SRMParams, remedy: str) -> None:
    if digest != params.digest():
        raise ValueError(
            f"{path} was made from parameters {digest}, not the given ones ({params.digest()}): "
            f"pass the same --params, or rerun `{remedy}`"
        )


def load_identification(
    out_dir: str | Path, params: SRMParams, *, path: str | Path | None = None
) -> tuple[PlantModel, BranchCentre]:
    """hat M, hat C, hat D, hat R and the loop's branch centre from DIR/identification.json (or
    ``path``), refused unless ``srm identify`` made it from ``params``."""
    path = Path(path) if path is not None else Path(out_dir) / IDENTIFICATION
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run `srm identify --out {path.parent}` first")
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    meta = data.get("meta") if isinstance(data, dict) else None
    truth = data.get("truth") if isinstance(data, dict) else None
    if not isinstance(meta, dict) or not isinstance(truth, dict) or "plant" not in data:
        raise ValueError(f"{path}: not an identification.json written by srm identify")
    _refuse_other_params(
        path, meta.get("params_digest"), params, f"srm identify --out {path.parent}"
    )
    if "branch_centre" not in truth:
        raise ValueError(
            f"{path} has no truth.branch_centre: rerun `srm identify --out {path.parent}`"
        )
    return PlantModel.from_dict(data["plant"]), BranchCentre.from_dict(truth["branch_centre"])


def load_estimators(
    out_dir: str | Path, params: SRMParams, *, bands: tuple[str, ...] = BANDS
) -> dict[str, Estimator]:
    """The trained estimators of DIR as streaming hat z sources, refused unless ``srm train``
    made them from ``params``."""
    from srm.learn.estimator import StreamingEstimator, load_checkpoint

    out = {}
    for band in bands:
        path = checkpoint_path(out_dir, band)
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: run `srm train --out {out_dir}` first")
        ckpt = load_checkpoint(path)
        _refuse_other_params(path, ckpt.params_digest, params, f"srm train --out {out_dir}")
        out[band] = LearnedEstimator(StreamingEstimator(ckpt.model), name=band)
    return out
