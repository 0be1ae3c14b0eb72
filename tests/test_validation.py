"""Nothing false, nothing corrupt: values are validated, parameters have physical bounds, and the
tracking results never claim what was not measured. One test per defect found by a tester."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from srm.experiments.track import FAILED, NOT_REPRODUCED, REPRODUCED, findings, results_markdown
from srm.learn.targets import BranchCentre
from srm.sysid.inertia import RodInertia
from srm.sysid.plant import PlantModel, TwinDivergedError, identify
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import ParameterError, load_params
from srm.twin.twin import SimulationDiverged

# --- the identified model's values ----------------------------------------------------------


def _plant_dict() -> dict:
    plant = PlantModel(
        inertia=RodInertia(mass_per_length=0.1716, length=0.1, rotary_per_length=1e-6),
        damping=8.6e-5,
        restorative=RestorativeMap(
            a=(0.013, 0.002, -0.004, 0.001, 5e-4), b=(0.012, 0.0, 0.0, 0.0, 0.0), c=1e-4
        ),
    )
    # Through JSON, as identification.json is read: "NaN" and "Infinity" parse to floats.
    return json.loads(json.dumps(plant.to_dict()))


def test_a_valid_plant_model_round_trips_unchanged():
    data = _plant_dict()
    assert PlantModel.from_dict(data).to_dict() == data


def test_nan_in_the_static_map_is_refused():
    data = _plant_dict()
    data["restorative"]["b"][2] = math.nan
    with pytest.raises(ValueError, match=r"plant.restorative: .*coefficient b\[2\] \(b3\) = nan"):
        PlantModel.from_dict(data)
    data = _plant_dict()
    data["restorative"]["c"] = math.inf
    with pytest.raises(ValueError, match=r"plant.restorative.c = inf .* finite"):
        PlantModel.from_dict(data)


def test_a_string_coefficient_is_refused():
    data = _plant_dict()
    data["restorative"]["a"][0] = "0.01"
    with pytest.raises(ValueError, match=r"a\[0\] \(a1\) = '0.01'"):
        PlantModel.from_dict(data)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan, 0.0, -1e-5, "1e-5", True])
def test_infinite_damping_is_refused(bad):
    data = _plant_dict()
    data["damping"] = bad
    with pytest.raises(ValueError, match=r"plant.damping \(hat D\) = .* allowed .*\(0, inf\)"):
        PlantModel.from_dict(data)


@pytest.mark.parametrize(
    ("field", "bad", "match"),
    [
        ("length", math.inf, r"RodInertia.length = inf is out of range"),
        ("length", 0.0, r"RodInertia.length = 0.0"),
        ("mass_per_length", math.nan, r"RodInertia.mass_per_length = nan"),
        ("rotary_per_length", -1.0, r"RodInertia.rotary_per_length = -1.0 .* \[0, inf\)"),
        (
            "mass_per_length",
            1e300,
            r"RodInertia: .*not a finite positive inertia",
        ),  # mu L^3 overflows
    ],
)
def test_non_finite_or_non_positive_inertia_is_refused(field, bad, match):
    data = _plant_dict()
    data["inertia"][field] = bad
    if field == "mass_per_length" and bad == 1e300:
        data["inertia"]["length"] = 1e10
    with pytest.raises(ValueError, match=r"plant.inertia: " + match):
        PlantModel.from_dict(data)


def test_nan_in_the_branch_centre_is_refused():
    good = {"x1": [-0.5, 0.0, 0.5], "z": [-1e-4, 0.0, 1e-4]}
    assert BranchCentre.from_dict(good).to_dict() == good
    with pytest.raises(ValueError, match=r"BranchCentre.z\[1\] = nan .* finite"):
        BranchCentre.from_dict({"x1": [-0.5, 0.0, 0.5], "z": [0.0, math.nan, 0.0]})
    with pytest.raises(ValueError, match=r"BranchCentre.x1\[2\] = inf"):
        BranchCentre.from_dict({"x1": [-0.5, 0.0, math.inf], "z": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"same length"):
        BranchCentre.from_dict({"x1": [-0.5, 0.0, 0.5], "z": [0.0, 0.0]})
    with pytest.raises(
        ValueError, match=r"increase strictly, got x1\[1\] = 0.5 then x1\[2\] = 0.2"
    ):
        BranchCentre.from_dict({"x1": [0.0, 0.5, 0.2], "z": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match=r"not a branch centre table"):
        BranchCentre.from_dict({"x1": ["a", "b"], "z": [0.0, 0.0]})


# --- the results never lie --------------------------------------------------------------------

SCHEMES = {
    "ki_4": ("baseline", "low_omega", "high_omega", "multi_modal"),
    "ki_10": ("baseline", "low_omega", "high_omega"),
}
# Tables of a realistic run (the first wave's default run), input to the findings logic.
DEFAULT_TABLES = {
    "ki_4": {
        "baseline": {"step": 6.071e-02, "sine": 7.879e-02, "all": 7.069e-02},
        "low_omega": {"step": 4.830e-02, "sine": 5.212e-02, "all": 5.032e-02},
        "high_omega": {"step": 3.269e-02, "sine": 2.450e-02, "all": 2.872e-02},
        "multi_modal": {"step": 4.830e-02, "sine": 2.449e-02, "all": 3.784e-02},
    },
    "ki_10": {
        "baseline": {"step": 4.461e-02, "sine": 6.353e-02, "all": 5.526e-02},
        "low_omega": {"step": 3.685e-02, "sine": 4.146e-02, "all": 3.931e-02},
        "high_omega": {"step": 3.217e-02, "sine": 1.880e-02, "all": 2.609e-02},
    },
}


def _runs(diverged: set[str] = frozenset(), saturated: float = 0.0) -> dict:
    return {
        key: {
            s: {
                "diverged": f"{key}/{s}" in diverged,
                "stopped_at_s": 1.24 if f"{key}/{s}" in diverged else None,
                "samples": 32 if f"{key}/{s}" in diverged else 1000,
                "saturated_fraction": saturated,
            }
            for s in schemes
        }
        for key, schemes in SCHEMES.items()
    }


def _results(tables: dict, runs: dict) -> dict:
    return {
        "tables": tables,
        "runs": runs,
        "reductions": {
            "multi_modal_vs_baseline_sine_ki_4": math.nan,
            "multi_modal_vs_baseline_sine_ki_10": math.nan,
        },
        "findings": findings(tables, runs),
        "estimators": {
            b: {"nrmse_vs_true_z": math.nan, "nrmse_vs_true_z_rel": math.nan}
            for b in ("low_omega", "high_omega")
        },
        "config": {"control_rate": 25.0, "seed": 0, "quick": True, "wall_s": 1.0},
    }


def test_the_default_findings_keep_their_verdicts():
    out = findings(DEFAULT_TABLES, _runs())
    # the last two: the waterbed's steps and high-omega's sines at k_I = 10 go the other way here
    assert [f["reproduced"] for f in out] == [True, True, True, False, True, False, False]
    assert [f["status"] for f in out] == [REPRODUCED] * 3 + [NOT_REPRODUCED, REPRODUCED] + [
        NOT_REPRODUCED
    ] * 2
    assert findings(DEFAULT_TABLES) == out  # runs only add failures


def test_a_diverged_run_makes_its_findings_failed():
    tables = json.loads(json.dumps(DEFAULT_TABLES))
    tables["ki_4"]["multi_modal"] = {seg: math.inf for seg in ("step", "sine", "all")}
    out = findings(tables, _runs({"ki_4/multi_modal"}))
    # The first three compare the multi-modal scheme: failed, never reproduced or not.
    for f in out[:3]:
        assert f["status"] == FAILED and f["reproduced"] is False
        assert "ki_4/multi_modal diverged at t = 1.24 s" in f["why"]
    assert [f["status"] for f in out[3:]] == [NOT_REPRODUCED, REPRODUCED] + [NOT_REPRODUCED] * 2
    md = results_markdown(_results(tables, _runs({"ki_4/multi_modal"})))
    assert "keeps the step RMSE within 10% of the baseline's (k_I = 4): FAILED" in md
    assert "ki_4/multi_modal: DIVERGED at t = 1.24 s, stopped after 32 samples" in md
    assert "| diverged / 1.509e-01 |" in md and "inf" not in md and "nan" not in md


def test_every_run_diverged_reproduces_nothing():
    # The tester's case: NaN in the static map, every run diverges, inf <= 1.1 inf was "reproduced".
    tables = {
        k: {s: {g: math.inf for g in ("step", "sine", "all")} for s in v}
        for k, v in SCHEMES.items()
    }
    every = {f"{k}/{s}" for k, v in SCHEMES.items() for s in v}
    for runs in (_runs(every), None):  # with and without the runs' statuses
        out = findings(tables, runs)
        assert all(f["status"] == FAILED and not f["reproduced"] for f in out)
    md = results_markdown(_results(tables, _runs(every)))
    assert ": reproduced" not in md and "NOT reproduced" not in md and "[x]" not in md
    assert "failed (not measured)" in md and "- low_omega: failed (its k_I = 4 run diverged)" in md


def test_a_nan_rmse_is_failed_not_compared():
    tables = json.loads(json.dumps(DEFAULT_TABLES))
    tables["ki_10"]["baseline"]["sine"] = math.nan
    out = findings(tables, _runs())
    assert out[1]["status"] == FAILED and "ki_10/baseline sine RMSE is nan" in out[1]["why"]
    assert out[0]["status"] == REPRODUCED


def test_a_saturated_run_is_reported():
    md = results_markdown(_results(DEFAULT_TABLES, _runs(saturated=0.125)))
    assert "- ki_4/baseline: the actuator saturated on 12.5% of the samples" in md


# --- physical bounds of the parameters ---------------------------------------------------------


def test_the_default_parameters_stay_valid_and_their_digest_unchanged():
    # Pins the committed models/srm.toml (the lab profile; its MJCF, models/srm.xml, carries the
    # same srm:params_digest). Update it only together with a deliberate change of the defaults.
    assert load_params().digest() == "92d157a8216db507"


@pytest.mark.parametrize(
    ("sections", "match"),
    [
        ({"geometry": {"length": 1e300}}, r"geometry.length = 1e\+300 is out of range: allowed"),
        ({"geometry": {"outer_radius": 1e300}}, r"geometry.outer_radius = 1e\+300"),
        ({"material": {"youngs_modulus": 1e300}}, r"material.youngs_modulus = 1e\+300"),
        ({"material": {"damping": 1e300}}, r"material.damping = 1e\+300"),
        ({"simulation": {"timestep": 1e-300}}, r"simulation.timestep = 1e-300"),
    ],
)
def test_length_1e300_is_refused(sections, match):
    with pytest.raises(ParameterError, match=match):
        load_params().replace(**sections)


def test_n_links_400_is_refused():
    with pytest.raises(ParameterError, match=r"simulation.n_links = 400 is out of range") as e:
        load_params().replace(simulation={"n_links": 400})
    assert "allowed [4, 100]" in str(e.value) and "N^2" in str(e.value)
    load_params().replace(simulation={"n_links": 80})  # the benchmark's largest N stays valid


@pytest.mark.parametrize("index", range(7))
def test_bouc_wen_beta_1e300_is_refused_or_reported(index):
    beta = [0.5, 0.5, 0.0, 0.0, 0.1, 0.05, 0.0]
    beta[index] = 1e300
    with pytest.raises(ParameterError, match=r"hysteresis.bw_beta = .* \|beta_i\| <= 10"):
        load_params().replace(hysteresis={"bw_beta": beta})


@pytest.mark.parametrize(
    ("hysteresis", "match"),
    [
        ({"yield_curvature": 1e-300}, r"hysteresis.yield_curvature = 1e-300 is out of range"),
        ({"pi_weights": [1e308, 0.15, 0.1, 0.05]}, r"hysteresis.pi_weights = .* \[0, 10\]"),
        ({"pi_thresholds": [1e-300, 1.0, 2.0, 4.0]}, r"hysteresis.pi_thresholds = .* 1/m"),
        ({"bw_beta": [math.nan, 0.5, 0, 0, 0, 0, 0]}, r"hysteresis.bw_beta must hold finite"),
        ({"pi_weights": [math.inf, 0.15, 0.1, 0.05]}, r"hysteresis.pi_weights must hold finite"),
        ({"pi_thresholds": [1.0] * 65, "pi_weights": [0.1] * 65}, r"65 stop operators"),
    ],
)
def test_element_parameters_that_diverge_at_once_are_refused(hysteresis, match):
    with pytest.raises(ParameterError, match=match):
        load_params().replace(hysteresis=hysteresis)


def test_overlapping_chambers_are_refused():
    with pytest.raises(ParameterError, match=r"the 60 chambers must not overlap"):
        load_params().replace(geometry={"n_chambers": 60})


# --- a twin that diverges during identification -----------------------------------------------


def test_a_twin_diverging_in_the_staircase_names_the_experiment_and_the_parameters():
    # Within every bound, and still unstable: the clear message, not a SimulationDiverged.
    params = load_params().replace(
        hysteresis={
            "bw_beta": [10.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            "yield_curvature": 0.01,
            "bw_A": 10.0,
            # The element shares E I: its small-strain share, ratio x bw_A, must stay below 1.
            "stiffness_ratio": 0.09,
        }
    )
    with pytest.raises(TwinDivergedError) as e:
        identify(params)
    msg = str(e.value)
    assert isinstance(e.value, ValueError)
    assert "diverged during the quasi-static staircase" in msg and "at t = " in msg
    for name in ("simulation.timestep", "hysteresis.yield_curvature", "material.youngs_modulus"):
        assert name in msg


def test_a_twin_diverging_in_the_free_decay_names_it(monkeypatch):
    import srm.sysid.plant as plant

    class _Fit:
        map = RestorativeMap(a=(0.01,) * 5, b=(0.01,) * 5, c=0.0)

    def diverge(*args, **kwargs):
        raise SimulationDiverged("twin diverged (x); restored", time=2.5, last_good_state={})

    monkeypatch.setattr(plant, "static_sweep", lambda *a, **k: None)
    monkeypatch.setattr(plant, "fit_loop", lambda loop: _Fit())
    monkeypatch.setattr(plant, "identify_damping", diverge)
    with pytest.raises(ValueError, match=r"diverged during the free decay .* at t = 2.5000 s"):
        identify(load_params(), twin_factory=lambda p, s: None)


def test_valid_branch_centre_arrays_are_kept_bitwise():
    x1 = np.array([-0.3, 0.1, 0.7])
    z = np.array([1e-4, -2e-5, 3e-4])
    c = BranchCentre(x1=x1, z=z)
    assert np.array_equal(c.x1, x1) and np.array_equal(c.z, z)
