"""Closed loop: every scheme's invariants, the 1-DoF plant, the twin, and the paper gains' rate."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from control.baseline import BaselineController, BaselineGains
from control.closed_loop import (
    SCHEMES,
    BoucWen,
    OneDofPlant,
    TrackingController,
    TwinPlant,
    linearised_loop_spectral_radius,
    make_controller,
    paper_gains_rate_finding,
    run_closed_loop,
    setpoint_stability_on_twin,
)
from control.estimators import LearnedEstimator, ZeroEstimator
from control.plant_model import PlantModel, RestorativeMap, RodInertia
from control.references import concatenate, sine_reference, step_reference
from learn.estimator import EstimatorConfig, LSTMEstimator, Normalisation, StreamingEstimator
from twin.params import load_params
from twin.twin import Twin

K = 0.0129  # N m/rad, E I / L of models/srm.toml's rod
M0 = 1.853e-6  # kg m^2, its CC inertia at x1 = 0


def linear_model(stiffness: float = K, *, damping: float = 1.9e-5) -> PlantModel:
    return PlantModel(
        inertia=RodInertia(mass_per_length=0.1716, length=0.06),
        damping=damping,
        restorative=RestorativeMap(a=(stiffness, 0, 0, 0, 0), b=(stiffness, 0, 0, 0, 0), c=0.0),
    )


def estimators(seed: int) -> dict[str, LearnedEstimator]:
    rng = np.random.default_rng(seed)
    norm = Normalisation(("x1", "x2", "tau"), (0.0, 0.0, 0.0), (0.5, 1.0, 0.01))
    out = {}
    for name in ("low_omega", "high_omega"):
        net = LSTMEstimator(EstimatorConfig(features=("x1", "x2", "tau")), norm)
        with torch.no_grad():
            for p in net.parameters():  # small weights: hat z of order 1e-4 N m
                p.copy_(torch.from_numpy(rng.normal(scale=0.3, size=tuple(p.shape))))
        out[name] = LearnedEstimator(StreamingEstimator(net), name=name)
    return out


def short_reference(rate: float) -> object:
    return concatenate(
        step_reference([0.3, 0.0], dwell=5.0, rate=rate),
        sine_reference(0.4, 1 / 6, duration=6.0, rate=rate, fade_in=3.0),
    )


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("plant_kind", ["one_dof", "twin"])
def test_every_scheme_same_seed_same_trajectory(scheme: str, plant_kind: str) -> None:
    """dm_control's suite invariant: same seed -> same trajectory; finite, declared shapes."""
    rate = 25.0
    ref = short_reference(rate)
    model = linear_model()
    runs = []
    for _ in range(2):
        if plant_kind == "twin":
            plant = TwinPlant(Twin(seed=7))
        else:
            plant = OneDofPlant(
                model,
                hysteresis=BoucWen(k_z=0.3 * K),
                substeps=10,
                noise=1.7e-3,
                rng=np.random.default_rng(7),
                tau_limit=0.015,
            )
        ctl = make_controller(scheme, model, estimators=estimators(1), reference=ref, rate=rate)
        runs.append(run_closed_loop(plant, ctl, ref))
    a, b = runs
    assert not a.diverged and a.scheme == scheme
    for name in ("t", "x1", "x2", "x1_true", "z_true", "z_hat", "tau", "tau_applied", "xi", "s"):
        va, vb = getattr(a, name), getattr(b, name)
        assert va.shape == (ref.n,)
        assert np.all(np.isfinite(va)), name
        assert np.array_equal(va, vb), name
    assert np.array_equal(a.mode, b.mode)
    assert np.all(np.abs(a.tau_applied) <= a.tau_applied.max())
    if scheme == "baseline":
        assert np.all(a.z_hat == 0.0)
    if scheme == "multi_modal":
        assert set(np.unique(a.mode)) == {0, 1}


def test_one_dof_plant_settles_on_the_static_map() -> None:
    """Constant tau, no hysteresis: the plant comes to rest where R(x1) = tau."""
    model = PlantModel(
        inertia=RodInertia(mass_per_length=0.1716, length=0.06),
        damping=2e-4,
        restorative=RestorativeMap(a=(K, 0, 0.1 * K, 0, 0), b=(K, 0, 0.1 * K, 0, 0), c=5e-4),
    )
    plant = OneDofPlant(model, rate=25.0)
    assert float(model.R(plant.x0[0])) == pytest.approx(0.0, abs=1e-15)
    for _ in range(100):
        m = plant.step(0.006)
    assert float(model.R(m.x1)) == pytest.approx(0.006, rel=1e-6)
    assert abs(m.x2) < 1e-6


def test_bouc_wen_loop_is_bounded_and_hysteretic() -> None:
    bw = BoucWen(k_z=1.0, beta=0.6, gamma=0.4)
    w, x, h = 0.0, 0.0, 1e-3
    ws = []
    for t in np.arange(0, 20, h):
        x2 = math.cos(t)  # x = sin t
        w += h * bw.rate(w, x2)
        x += h * x2
        ws.append((x, w))
        assert abs(w) <= bw.w_max + 1e-9
    xs, wss = np.array(ws).T
    up = wss[(np.abs(xs) < 0.01) & (np.cos(np.arange(0, 20, h)) > 0)]
    down = wss[(np.abs(xs) < 0.01) & (np.cos(np.arange(0, 20, h)) < 0)]
    # z at x = 0 depends on the direction, the loading branch above: it dissipates energy
    assert down[-1] < 0 < up[-1]


def test_twin_plant_clips_to_the_command_limit() -> None:
    twin = Twin(seed=0)
    plant = TwinPlant(twin)
    assert plant.tau_limit == pytest.approx(twin.gamma * twin.params.pneumatics.command_limit)
    plant.reset()
    plant.step(10.0)
    assert twin.command == pytest.approx(twin.params.pneumatics.command_limit)
    plant.step(-10.0)
    assert twin.command == pytest.approx(-twin.params.pneumatics.command_limit)


def test_paper_gains_hold_a_set_point_on_the_twin_at_the_sensor_rate() -> None:
    finding = paper_gains_rate_finding()
    check = setpoint_stability_on_twin(finding.sensor_rate, k_I=4.0)
    assert check.stable == finding.stable_at_sensor_rate
    assert not check.diverged and check.late_max_error < check.early_max_error


def test_linearised_loop_agrees_with_simulation() -> None:
    """The sampled-loop eigenvalues predict the 1-DoF simulation: stable with hat K = K,
    unstable with hat K = 1.6 K (the cancellation then over-compensates the spring)."""
    p = load_params()
    common = {"inertia": M0, "stiffness": K, "damping": 1.9e-5, "regulator_lag": 0.05}
    rho_ok = linearised_loop_spectral_radius(25.0, **common, velocity_cutoff=4.0)
    rho_bad = linearised_loop_spectral_radius(
        25.0, **common, velocity_cutoff=4.0, model_stiffness=1.6 * K
    )
    assert rho_ok < 1.0 < rho_bad
    assert rho_ok == pytest.approx(paper_gains_rate_finding().spectral_radius_25hz, abs=2e-3)
    assert p.pneumatics.regulator_time_constant == 0.05
    ref = step_reference([0.2], dwell=20.0, rate=25.0)
    runs = []
    for k_hat in (K, 1.6 * K):
        plant = OneDofPlant(linear_model(), rate=25.0, substeps=20, lag=0.05)
        ctl = TrackingController(
            BaselineController(linear_model(k_hat), rate=25.0), ZeroEstimator()
        )
        runs.append(run_closed_loop(plant, ctl, ref, abort_angle=3.0))
    ok, bad = runs
    e = np.abs(ok.error)
    assert not ok.diverged and e[-100:].max() < 0.5 * e[100:200].max()  # contracts
    assert bad.diverged  # leaves +-3 rad


def test_make_controller_and_loop_errors() -> None:
    model = linear_model()
    with pytest.raises(ValueError, match="scheme must be one of"):
        make_controller("pid", model)
    with pytest.raises(ValueError, match="needs an estimator 'low_omega'"):
        make_controller("low_omega", model)
    with pytest.raises(ValueError, match="needs the reference"):
        make_controller("multi_modal", model, estimators=estimators(0))
    ctl = make_controller("baseline", model, gains=BaselineGains(k_I=10.0), rate=50.0)
    with pytest.raises(ValueError, match="share one rate"):
        run_closed_loop(OneDofPlant(model), ctl, step_reference([0.1], dwell=2.0))
