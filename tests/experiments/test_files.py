"""The file contract's loaders: identification.json and the checkpoints are refused, with one
clear error naming the file and the field, when changed since written or malformed; the manifest
of ``srm reproduce`` too."""

from __future__ import annotations

import copy
import json
import re
import struct
from pathlib import Path
from typing import Any

import pytest
import torch
from srm.experiments import files
from srm.experiments.reproduce import load_manifest, write_manifest
from srm.learn.estimator import EstimatorConfig, LSTMEstimator, Normalisation, save_checkpoint
from srm.sysid.inertia import RodInertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap
from srm.twin.atomic import atomic_write_json, atomic_write_text
from srm.twin.params import load_params

PLANT = PlantModel(
    inertia=RodInertia(mass_per_length=10.0, length=0.5),
    damping=0.1,
    restorative=RestorativeMap(a=(2.0, 0.3, 0.5, 0.0, 0.0), b=(2.0, -0.2, 0.8, 0.0, 0.0), c=0.05),
)


@pytest.fixture(scope="module")
def params():
    return load_params()


def _identification(params) -> dict[str, Any]:
    """What ``srm identify`` writes, small: the loaders' fields and a few others."""
    return {
        "damping": PLANT.D,
        "restorative": {"a": list(PLANT.restorative.a), "b": list(PLANT.restorative.b)},
        "plant": PLANT.to_dict(),
        "loop": {"tau": [0.0, 0.01, 0.02], "x1_ascending": [0.0, 0.1, 0.3]},
        "truth": {
            "branch_centre": {"x1": [-0.1, 0.0, 0.25, 0.5], "z": [-1e-3, 0.0, 4e-4, 1.25e-3]},
            "D": 0.098,
        },
        "config": {"sweep": {"step": 0.05}},
        "meta": {"seed": 0, "quick": True, "params_digest": params.digest(), "wall_s": 1.5},
    }


def _write(tmp_path: Path, data: dict[str, Any], *, seal: bool = True) -> Path:
    path = tmp_path / files.IDENTIFICATION
    atomic_write_json(path, files.seal_identification(data) if seal else data)
    return path


def _edit(data: dict[str, Any], field: str, value: Any) -> dict[str, Any]:
    """``data`` with ``field`` (dotted) set to ``value``, or deleted when value is ``...``."""
    data = copy.deepcopy(data)
    *parents, last = field.split(".")
    node = data
    for key in parents:
        node = node[key]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return data


def test_identification_round_trip(tmp_path, params):
    _write(tmp_path, _identification(params))
    plant, centre = files.load_identification(tmp_path, params)
    assert plant.to_dict() == PLANT.to_dict()
    assert centre.x1.tolist() == [-0.1, 0.0, 0.25, 0.5]
    text = (tmp_path / files.IDENTIFICATION).read_text()
    # The digest is one field added last; everything else is what the writer gave.
    data = json.loads(text)
    assert list(data)[-1] == "content_sha256" and re.fullmatch(
        r"[0-9a-f]{64}", data.pop("content_sha256")
    )
    assert data == _identification(params)


def test_a_changed_digit_in_identification_json_is_refused(tmp_path, params):
    """Every digit of the file changed in turn: refused, or (a digit that does not change the
    parsed value) the same plant model and branch centre."""
    path = _write(tmp_path, _identification(params))
    text = path.read_text()
    ref_plant, ref_centre = files.load_identification(tmp_path, params)
    digits = [i for i, ch in enumerate(text) if ch.isdigit()]
    assert len(digits) > 100
    refused = 0
    for i in digits:
        changed = text[:i] + str((int(text[i]) + 1) % 10) + text[i + 1 :]
        atomic_write_text(path, changed)
        try:
            plant, centre = files.load_identification(tmp_path, params)
        except ValueError as exc:
            assert str(path) in str(exc) and "srm identify" in str(exc), str(exc)
            refused += 1
            continue
        # Accepted only where the new spelling is the same double (a 17th significant digit)
        assert json.loads(changed) == json.loads(text), f"digit {i} changed the content"
        assert plant.to_dict() == ref_plant.to_dict()
        assert centre.to_dict() == ref_centre.to_dict()
    assert refused >= 0.95 * len(digits)


def test_an_edited_identification_json_is_refused(tmp_path, params):
    data = _edit(_identification(params), "plant.damping", 0.2)
    old_digest = files.seal_identification(_identification(params))["content_sha256"]
    _write(tmp_path, {**data, "content_sha256": old_digest}, seal=False)
    with pytest.raises(ValueError, match="content does not match its content_sha256"):
        files.load_identification(tmp_path, params)


def test_an_identification_json_without_a_digest_is_refused(tmp_path, params):
    _write(tmp_path, _identification(params), seal=False)
    with pytest.raises(ValueError, match=r"no content_sha256.*rerun `srm identify --out"):
        files.load_identification(tmp_path, params)


def test_identification_json_with_meta_as_a_list_is_refused(tmp_path, params):
    _write(tmp_path, _edit(_identification(params), "meta", [0, True]))
    with pytest.raises(ValueError, match=r"field 'meta' is \[0, True\], expected an object"):
        files.load_identification(tmp_path, params)


def test_identification_json_with_truth_null_is_refused(tmp_path, params):
    _write(tmp_path, _edit(_identification(params), "truth", None))
    with pytest.raises(ValueError, match="field 'truth' is None, expected an object"):
        files.load_identification(tmp_path, params)


@pytest.mark.parametrize(
    "field",
    [
        "meta",
        "plant",
        "truth",
        "meta.params_digest",
        "plant.inertia",
        "plant.inertia.length",
        "plant.damping",
        "plant.restorative",
        "plant.restorative.c",
        "truth.branch_centre",
        "truth.branch_centre.z",
    ],
)
def test_identification_json_with_missing_keys_is_refused(tmp_path, params, field):
    path = _write(tmp_path, _edit(_identification(params), field, ...))
    with pytest.raises(ValueError, match=rf"field '{re.escape(field)}' is missing") as err:
        files.load_identification(tmp_path, params)
    assert str(path) in str(err.value) and "rerun `srm identify" in str(err.value)


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("plant", "model", "an object"),
        ("meta.params_digest", 42, "a string"),
        ("meta.seed", 1.5, "an integer"),
        ("meta.quick", "yes", "true or false"),
        ("plant.damping", "0.1", "a number"),
        ("plant.damping", True, "a number"),
        ("plant.inertia", [10.0, 0.5], "an object"),
        ("plant.inertia.length", None, "a number"),
        ("plant.restorative.a", "2.0", "a list"),
        ("plant.restorative.a", [2.0, "0.3", 0.5, 0.0, 0.0], "a number"),
        ("plant.restorative.c", [0.05], "a number"),
        ("truth.branch_centre", [[0.0, 1.0]], "an object"),
        ("truth.branch_centre.x1", [-0.1, 0.0, float("nan"), 0.5], "a finite number"),
        ("truth.branch_centre.z", [0.0, 1.0], "a list of 4 entries"),
        ("truth.branch_centre.x1", [0.0], "a list of at least 2 points"),
        ("loop", [1, 2], "an object"),
    ],
)
def test_identification_json_fields_of_the_wrong_type_are_refused(
    tmp_path, params, field, value, allowed
):
    path = _write(tmp_path, _edit(_identification(params), field, value))
    message = rf"field '{re.escape(field)}(\[\d+\])?' is .*expected ({allowed})"
    with pytest.raises(ValueError, match=message) as err:
        files.load_identification(tmp_path, params)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(
    ("field", "value"),
    [("plant.damping", 0.0), ("plant.damping", -0.1), ("plant.damping", float("inf"))],
)
def test_identification_json_with_a_bad_plant_value_is_refused(tmp_path, params, field, value):
    """The plant model's own checks (``PlantModel.from_dict``) come out as one ValueError."""
    path = _write(tmp_path, _edit(_identification(params), field, value))
    with pytest.raises(ValueError, match="damping") as err:
        files.load_identification(tmp_path, params)
    assert str(path) in str(err.value)


def test_identification_json_with_a_decreasing_branch_centre_is_refused(tmp_path, params):
    _write(tmp_path, _edit(_identification(params), "truth.branch_centre.x1", [0.0, 0.2, 0.1, 0.5]))
    with pytest.raises(ValueError, match=str(tmp_path)):
        files.load_identification(tmp_path, params)


def test_identification_json_that_is_not_an_object_is_refused(tmp_path, params):
    atomic_write_text(tmp_path / files.IDENTIFICATION, "[1, 2, 3]\n")
    with pytest.raises(ValueError, match="expected a JSON object"):
        files.load_identification(tmp_path, params)
    atomic_write_text(tmp_path / files.IDENTIFICATION, '{"meta": ')
    with pytest.raises(ValueError, match="not JSON"):
        files.load_identification(tmp_path, params)


def test_identification_json_of_other_parameters_is_refused(tmp_path, params):
    _write(tmp_path, _edit(_identification(params), "meta.params_digest", "0" * 16))
    with pytest.raises(ValueError, match="made from parameters 0000000000000000"):
        files.load_identification(tmp_path, params)


# --- checkpoints through the contract, and the command line ------------------------------------


def _checkpoints(out: Path, params) -> None:
    norm = Normalisation(("x1", "x2", "tau"), (0.1, 0.0, 1e-3), (0.5, 2.0, 5e-3))
    torch.manual_seed(0)
    for band in files.BANDS:
        model = LSTMEstimator(EstimatorConfig(), norm).eval()
        save_checkpoint(
            files.checkpoint_path(out, band),
            model,
            band=band,
            train_config={},
            metrics={},
            params_digest=params.digest(),
        )


def _flip_a_weight(path: Path) -> None:
    """One bit of the last tensor record (``head.bias``'s bytes, before the zip's directory)."""
    import zipfile

    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = max(
            (i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.header_offset
        )
    at = info.header_offset
    name_len, extra_len = struct.unpack("<HH", data[at + 26 : at + 30])  # the local header
    start = at + 30 + name_len + extra_len
    data[start] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_flipped_bit_in_the_low_omega_weights_is_refused_by_the_contract(tmp_path, params):
    _checkpoints(tmp_path, params)
    assert set(files.load_estimators(tmp_path, params)) == set(files.BANDS)
    _flip_a_weight(files.checkpoint_path(tmp_path, "low_omega"))
    with pytest.raises(ValueError, match=r"low_omega\.pt: content does not match"):
        files.load_estimators(tmp_path, params)


def _one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"srm {command}: error: "), err
    return err[0]


def test_srm_track_prints_one_line_for_a_flipped_checkpoint_bit(tmp_path, params, capsys):
    from srm.experiments.cli import main

    _write(tmp_path, _identification(params))
    _checkpoints(tmp_path, params)
    _flip_a_weight(files.checkpoint_path(tmp_path, "low_omega"))
    assert main(["track", "--out", str(tmp_path), "--quick"]) == 2
    assert "low_omega.pt: content does not match" in _one_error_line(capsys, "track")
    assert not (tmp_path / files.RESULTS_JSON).exists()


def test_srm_track_prints_one_line_for_meta_as_a_list(tmp_path, params, capsys):
    from srm.experiments.cli import main

    _write(tmp_path, _edit(_identification(params), "meta", []))
    assert main(["track", "--out", str(tmp_path), "--quick"]) == 2
    assert "field 'meta' is []" in _one_error_line(capsys, "track")


def test_srm_train_plant_prints_one_line_for_truth_null(tmp_path, params, capsys):
    from srm.experiments.cli import main

    path = _write(tmp_path / "in", _edit(_identification(params), "truth", None))
    assert main(["train", "--out", str(tmp_path / "out"), "--quick", "--plant", str(path)]) == 2
    assert "field 'truth' is None" in _one_error_line(capsys, "train")


# --- the manifest of srm reproduce ----------------------------------------------------------


def test_manifest_round_trip_and_an_edit_is_refused(tmp_path):
    assert load_manifest(tmp_path) == {}
    manifest = {"identify": {"key": "0123456789abcdef"}, "timings": {"identify_s": 1.5}}
    write_manifest(tmp_path, manifest)
    assert load_manifest(tmp_path) == manifest
    path = tmp_path / files.MANIFEST
    path.write_text(path.read_text().replace("0123456789abcdef", "0123456789abcdee"))
    with pytest.raises(ValueError, match=r"content does not match.*srm reproduce --force"):
        load_manifest(tmp_path)
    path.write_text('{"identify": ')
    with pytest.raises(ValueError, match="not JSON"):
        load_manifest(tmp_path)
    path.write_text(json.dumps(manifest))  # no digest: refused, not trusted
    with pytest.raises(ValueError, match="no content_sha256"):
        load_manifest(tmp_path)


def test_manifest_with_a_malformed_entry_is_refused(tmp_path):
    from srm.twin.atomic import seal_json

    atomic_write_json(tmp_path / files.MANIFEST, seal_json({"identify": ["key"]}))
    with pytest.raises(ValueError, match="field 'identify' is \\['key'\\], expected an object"):
        load_manifest(tmp_path)
