"""`srm reproduce --dof 2`: the planar tables through the 2-DoF path with the second axis locked,
and the quick run end to end (every file of its contract, loadable, the manifest sealed)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from srm.control.baseline import BaselineGains, PerAxisModel2D
from srm.control.controller import PerAxisEstimator2D, make_controller, make_controller_2d
from srm.control.estimators import LearnedEstimator, ZeroEstimator
from srm.control.loop import run_closed_loop, run_closed_loop_2d
from srm.control.plants import TwinPlant, TwinPlant2D
from srm.control.references import lift_reference
from srm.experiments.track import SEGMENTS, TrackConfig
from srm.learn.estimator import EstimatorConfig, LSTMEstimator, Normalisation, StreamingEstimator
from srm.sysid.inertia import nominal_inertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import load_params
from srm.twin.twin import Twin, Twin2D

P = load_params()
K = P.bending_stiffness / P.geometry.length  # N m/rad, E I / L
G0 = P.mass_per_length * P.mounting.gravity * P.geometry.length**2 / 6  # N m, gravity at x1 = 0
# The planar Bouc-Wen that the isotropic 2-D element is on one axis (n = 2, no b2..b6; see
# tests/control/test_loop2d.py), the sensor noise off: axis b then reads exactly 0.
LOCKED = P.replace(
    hysteresis={"type": "bouc_wen", "bw_n": 2.0, "bw_beta": [0.5, 0.5, 0, 0, 0, 0, 0]},
    sensor={"angle_noise": 0.0},
)


def _model(offset: float) -> PlantModel:
    return PlantModel(
        inertia=nominal_inertia(P),
        damping=P.material.damping,
        restorative=RestorativeMap(a=(K, 0, 0, 0, 0), b=(K, 0, 0, 0, 0), c=offset),
    )


def _network(seed: int) -> LSTMEstimator:
    """Table I's network with seeded initial weights: the test is of the pipeline, not of what
    the network learned; any weights give a non-zero, state-carrying hat z."""
    torch.manual_seed(seed)
    cfg = EstimatorConfig()
    n = len(cfg.features)
    norm = Normalisation(features=cfg.features, mean=(0.0,) * n, std=(0.3, 0.5, 5e-3)[:n])
    return LSTMEstimator(cfg, norm).eval()


def _planar(net: LSTMEstimator, name: str) -> LearnedEstimator:
    return LearnedEstimator(StreamingEstimator(net), name=name)


@pytest.mark.parametrize("k_i", [4.0, 10.0])
def test_the_planar_tables_are_the_2dof_paths_with_the_second_axis_locked(k_i: float) -> None:
    """The quick paper trajectory (steps, then a sine), each of the paper's four schemes: the
    planar loop (make_controller, TwinPlant, Twin) against the 2-DoF path (make_controller_2d
    with the planar network on axis a, TwinPlant2D, Twin2D, the 2-D classifier) on the reference
    lifted onto axis a. Every table cell (step, sine, all) agrees to 1e-12 rad, and axis b stays
    exactly 0."""
    reference = TrackConfig(control_rate=P.sensor.rate, quick=True, seed=0).reference()
    nets = {"low_omega": _network(1), "high_omega": _network(2)}
    model_a, model_b = _model(G0), _model(0.0)
    gains = BaselineGains(k_I=k_i)
    for scheme in ("baseline", "low_omega", "high_omega", "multi_modal"):
        planar = run_closed_loop(
            TwinPlant(Twin(LOCKED, seed=5)),
            make_controller(
                scheme,
                model_a,
                gains=gains,
                estimators={b: _planar(n, b) for b, n in nets.items()},
                reference=reference,
            ),
            reference,
        )
        # b has no hysteresis to estimate when it is locked (z_b = 0 exactly): no estimator there
        # (a network would add its bias, and b would move)
        per_axis = {
            b: PerAxisEstimator2D(_planar(n, b), ZeroEstimator(), name=b) for b, n in nets.items()
        }
        two = run_closed_loop_2d(
            TwinPlant2D(Twin2D(LOCKED, seed=5)),
            make_controller_2d(
                scheme,
                PerAxisModel2D(model_a, model_b),
                gains=gains,
                estimators=per_axis,
                reference=lift_reference(reference, 0.0) if scheme == "multi_modal" else None,
            ),
            lift_reference(reference, 0.0),
        )
        assert not planar.diverged and not two.diverged
        for seg in SEGMENTS:
            s = None if seg == "all" else seg
            assert abs(two.rmse(s, axis=0) - planar.rmse(s)) <= 1e-12, (scheme, seg)
        assert np.all(two.x1[:, 1] == 0.0) and np.all(two.x1_true[:, 1] == 0.0), scheme
        if scheme != "baseline":
            assert np.abs(planar.z_hat).max() > 0  # the estimator acted
            np.testing.assert_allclose(two.z_hat[:, 0], planar.z_hat, rtol=0, atol=1e-15)
        if scheme == "multi_modal":
            assert np.array_equal(two.mode, planar.mode)
            assert set(np.unique(planar.mode)) == {0, 1}


# --- the quick run end to end -------------------------------------------------------------------


@pytest.fixture(scope="module")
def quick_2d(tmp_path_factory):
    from srm.experiments.cli import main

    out = tmp_path_factory.mktemp("reproduce2d")
    assert main(["reproduce", "--dof", "2", "--out", str(out), "--quick", "--seed", "0"]) == 0
    return out


@pytest.mark.slow
def test_reproduce_dof2_quick_writes_its_contract(quick_2d) -> None:
    from srm.experiments import files
    from srm.experiments.reproduce2d import SCHEMES_2D, suite_2d
    from srm.learn.dataset2d import load_dataset_2d
    from srm.learn.estimator import load_checkpoint_2d

    out = quick_2d
    results = json.loads((out / files.RESULTS_2D_JSON).read_text())
    names = [c.name for c in suite_2d(quick=True)]
    assert [r["name"] for r in results["references"]] == names
    cells = {(r["scheme"], r["reference"]): r for r in results["rows"]}
    assert set(cells) == {(s, n) for s in SCHEMES_2D for n in names}
    for row in cells.values():
        assert not row["diverged"]
        # the tip-angle distance is the hypot of the axes' RMSEs
        assert row["rmse"] == pytest.approx(math.hypot(row["rmse_a"], row["rmse_b"]), rel=1e-12)
        assert 0 < row["rmse"] < 0.6
    md = (out / files.RESULTS_2D_MD).read_text()
    assert all(n in md for n in names) and all(f"| {s} |" in md for s in SCHEMES_2D)
    plant = files.load_identification_2d(out, P, quick=True)
    assert all(g > 0 for g in plant.gamma)
    for band in ("low_omega", "high_omega"):
        ckpt = load_checkpoint_2d(files.checkpoint_path_2d(out, band))
        assert ckpt.model.config.hidden_size == 10
        ds = load_dataset_2d(out / files.DATA_2D_DIR / band, params_digest=P.digest())
        assert ds.x1.shape[-1] == 2 and ds.kind == "per_axis"
    assert (out / files.FIG_2D).stat().st_size > 10_000
    assert (out / files.RECORDING_2D).stat().st_size > 0
    training = json.loads((out / files.TRAINING_2D).read_text())
    for band in ("low_omega", "high_omega"):
        vals = training["estimators"][band]["validation"][band]
        assert all(math.isfinite(v) for v in vals.values())


@pytest.mark.slow
def test_reproduce_dof2_refuses_a_changed_manifest_and_other_parameters(quick_2d, tmp_path):
    import shutil

    from srm.experiments import files
    from srm.experiments.reproduce2d import run_reproduce_2d

    out = tmp_path / "copy"
    shutil.copytree(quick_2d, out)
    manifest = json.loads((out / files.MANIFEST_2D).read_text())
    assert {"identify", "train", "timings"} <= set(manifest)
    manifest["train"]["key"] = "0" * 16
    (out / files.MANIFEST_2D).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="--dof 2 --force"):
        run_reproduce_2d(P, out, quick=True, seed=0)
    other = P.replace(material={"damping": 2 * P.material.damping})
    with pytest.raises(ValueError, match="made from parameters"):
        files.load_identification_2d(quick_2d, other, quick=True)
    with pytest.raises(ValueError, match="pass --quick"):
        files.load_identification_2d(quick_2d, P, quick=False)
