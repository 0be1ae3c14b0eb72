"""The file contract of ``srm --out DIR``: every path a job writes, and the only loaders of what
one job hands the next (``identification.json``, the estimator checkpoints).

A loader refuses a file made from other parameters (its params digest differs), a file changed
after it was written (its ``content_sha256`` differs) or one with a malformed field, and names the
job that makes a fresh one; it never repairs or completes an old file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from srm.control.estimators import Estimator, LearnedEstimator
from srm.learn.targets import BranchCentre
from srm.sysid.plant import PlantModel
from srm.sysid.plant2d import PlantModel2D
from srm.twin.atomic import FileCheck, seal_json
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
# srm reproduce --dof 2 (srm.experiments.reproduce2d), beside the planar files
IDENTIFICATION_2D = "identification_2d.json"
DATA_2D_DIR = "data_2d"  # data_2d/<band>.npz + .json
ESTIMATORS_2D_DIR = "estimators_2d"  # estimators_2d/<band>.pt + <band>_loss.png
TRAINING_2D = "training_2d.json"
RESULTS_2D_JSON = "results_2d.json"
RESULTS_2D_MD = "results_2d.md"
FIG_2D = "fig_2dof_tip_angle_tracking.png"
RECORDING_2D = "recording_2d.rrd"
MANIFEST_2D = "manifest_2d.json"


def checkpoint_path(out_dir: str | Path, band: str) -> Path:
    """DIR/estimators/<band>.pt."""
    return Path(out_dir) / ESTIMATORS_DIR / f"{band}.pt"


def checkpoint_path_2d(out_dir: str | Path, band: str) -> Path:
    """DIR/estimators_2d/<band>.pt."""
    return Path(out_dir) / ESTIMATORS_2D_DIR / f"{band}.pt"


def _refuse_other_params(path: Path, digest: Any, params: SRMParams, remedy: str) -> None:
    if digest != params.digest():
        raise ValueError(
            f"{path} was made from parameters {digest}, not the given ones ({params.digest()}): "
            f"pass the same --params and --set, or rerun `{remedy}`"
        )


def profile_name(quick: bool) -> str:
    """How a profile is named to the user: ``--quick`` or ``the default profile``."""
    return "--quick" if quick else "the default profile"


def _refuse_other_profile(what: str, made_quick: Any, quick: bool | None, remedy: str) -> None:
    """``what`` (a file or DIR) was made with ``made_quick``; this run is ``quick`` (None: any).
    A file that does not record its profile is taken as it is."""
    if quick is None or not isinstance(made_quick, bool) or made_quick == quick:
        return
    flag = "pass --quick" if made_quick else "drop --quick"
    raise ValueError(
        f"{what} with {profile_name(made_quick)}; this run is "
        f"{'the quick profile (--quick)' if quick else 'the default profile'}: {flag}, "
        f"or rerun `{remedy}`"
    )


def seal_identification(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with its ``content_sha256`` (over the canonical JSON of all else) added last:
    what ``srm identify`` writes and ``load_identification`` verifies."""
    return seal_json(result)


def _check_identification(data: dict[str, Any], check: FileCheck) -> None:
    """The structure of what the loaders read: objects, lists, keys and numeric types. The plant
    model's values (finite, damping > 0, inertia > 0) are ``PlantModel.from_dict``'s to judge."""
    meta = check.mapping(check.get(data, "meta"), "meta", ("params_digest",))
    check.string(meta["params_digest"], "meta.params_digest")
    if "seed" in meta:
        check.integer(meta["seed"], "meta.seed")
    if "quick" in meta and not isinstance(meta["quick"], bool):
        raise check.error("meta.quick", meta["quick"], "true or false")
    plant = check.mapping(check.get(data, "plant"), "plant", ("inertia", "damping", "restorative"))
    inertia = check.mapping(plant["inertia"], "plant.inertia", ("mass_per_length", "length"))
    for key, value in inertia.items():
        check.number(value, f"plant.inertia.{key}", finite=False)
    check.number(plant["damping"], "plant.damping", finite=False)
    rest = check.mapping(plant["restorative"], "plant.restorative", ("a", "b", "c"))
    check.numbers(rest["a"], "plant.restorative.a", finite=False)
    check.numbers(rest["b"], "plant.restorative.b", finite=False)
    check.number(rest["c"], "plant.restorative.c", finite=False)
    truth = check.mapping(check.get(data, "truth"), "truth", ("branch_centre",))
    centre = check.mapping(truth["branch_centre"], "truth.branch_centre", ("x1", "z"))
    n = len(check.numbers(centre["x1"], "truth.branch_centre.x1"))
    if n < 2:
        raise check.error("truth.branch_centre.x1", centre["x1"], "a list of at least 2 points")
    check.numbers(centre["z"], "truth.branch_centre.z", length=n)
    for key in ("loop", "config"):
        if key in data:
            check.mapping(data[key], key)


def load_identification(
    out_dir: str | Path,
    params: SRMParams,
    *,
    path: str | Path | None = None,
    quick: bool | None = None,
    remedy: str | None = None,
) -> tuple[PlantModel, BranchCentre]:
    """hat M, hat C, hat D, hat R and the loop's branch centre from DIR/identification.json (or
    ``path``), refused unless ``srm identify`` made it from ``params`` and it is unchanged since,
    and, given ``quick``, with that profile (``meta.quick``). ``remedy``: the command the errors
    name (default ``srm identify --out DIR``, with ``--quick`` for a quick run)."""
    path = Path(path) if path is not None else Path(out_dir) / IDENTIFICATION
    q = " --quick" if quick else ""
    remedy = remedy or f"srm identify --out {path.parent}{q}"
    if not path.exists():
        raise FileNotFoundError(
            f"{path} is missing: run `srm identify --out {path.parent}{q}` first"
        )
    check = FileCheck(path, f"rerun `{remedy}`")
    data = check.read_sealed()
    _check_identification(data, check)
    _refuse_other_params(path, data["meta"]["params_digest"], params, remedy)
    _refuse_other_profile(f"{path.parent} was identified", data["meta"].get("quick"), quick, remedy)
    try:
        plant = PlantModel.from_dict(data["plant"])
        centre = BranchCentre.from_dict(data["truth"]["branch_centre"])
    except ValueError as exc:  # the values: finite coefficients, damping > 0, inertia > 0
        raise ValueError(f"{path}: {exc}; {check.remedy}") from None
    return plant, centre


def load_identification_2d(
    out_dir: str | Path, params: SRMParams, *, quick: bool | None = None
) -> PlantModel2D:
    """The 2-DoF model (``PlantModel2D``) from DIR/identification_2d.json, refused unless
    ``srm reproduce --dof 2`` made it from ``params`` (and, given ``quick``, with that profile) and
    it is unchanged since."""
    path = Path(out_dir) / IDENTIFICATION_2D
    q = " --quick" if quick else ""
    remedy = f"srm reproduce --dof 2 --force --out {path.parent}{q}"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: run `{remedy}`")
    check = FileCheck(path, f"rerun `{remedy}`")
    data = check.read_sealed()
    meta = check.mapping(check.get(data, "meta"), "meta", ("params_digest",))
    check.string(meta["params_digest"], "meta.params_digest")
    _refuse_other_params(path, meta["params_digest"], params, remedy)
    _refuse_other_profile(f"{path.parent} was identified", meta.get("quick"), quick, remedy)
    try:
        return PlantModel2D.from_dict(check.mapping(check.get(data, "plant"), "plant"))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}; {check.remedy}") from None


def training_profile(out_dir: str | Path) -> bool | None:
    """Whether DIR/training.json was trained with --quick (its ``quick``), None when unknown."""
    path = Path(out_dir) / TRAINING
    try:
        quick = json.loads(path.read_text()).get("quick")
    except (FileNotFoundError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return None
    return quick if isinstance(quick, bool) else None


def load_estimators(
    out_dir: str | Path,
    params: SRMParams,
    *,
    bands: tuple[str, ...] = BANDS,
    quick: bool | None = None,
    remedy: str | None = None,
) -> dict[str, Estimator]:
    """The trained estimators of DIR as streaming hat z sources, refused unless ``srm train``
    made them from ``params`` and, given ``quick``, with that profile (training.json's
    ``quick``). ``remedy``: the command the errors name (default ``srm train --out DIR``)."""
    from srm.learn.estimator import StreamingEstimator, load_checkpoint

    q = " --quick" if quick else ""
    remedy = remedy or f"srm train --out {out_dir}{q}"
    out: dict[str, Estimator] = {}
    if bands:
        _refuse_other_profile(f"{out_dir} was trained", training_profile(out_dir), quick, remedy)
    for band in bands:
        path = checkpoint_path(out_dir, band)
        if not path.exists():
            raise FileNotFoundError(f"{path} is missing: run `srm train --out {out_dir}{q}` first")
        ckpt = load_checkpoint(path)
        _refuse_other_params(path, ckpt.params_digest, params, remedy)
        out[band] = LearnedEstimator(StreamingEstimator(ckpt.model), name=band)
    return out
