"""Closed loop: every scheme's invariants, the 1-DoF plant and the twin as plants."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from srm.control.baseline import BaselineGains
from srm.control.controller import SCHEMES, make_controller
from srm.control.estimators import LearnedEstimator
from srm.control.loop import run_closed_loop
from srm.control.plants import OneDofPlant, TwinPlant, bouc_wen
from srm.control.references import concatenate, sine_reference, step_reference
from srm.learn.estimator import EstimatorConfig, LSTMEstimator, Normalisation, StreamingEstimator
from srm.sysid.inertia import RodInertia, nominal_inertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import load_params
from srm.twin.twin import Twin

P = load_params()  # models/srm.toml
K = P.bending_stiffness / P.geometry.length  # N m/rad, E I / L of its rod
D = P.material.damping  # N m s/rad
# N m, the gravity moment of a uniform CC arc clamped horizontally, at x1 = 0: mu g L^2 / 6
G0 = P.mass_per_length * P.mounting.gravity * P.geometry.length**2 / 6


def linear_model(stiffness: float = K, *, damping: float = D, offset: float = 0.0) -> PlantModel:
    """The CC rod of models/srm.toml with R = stiffness x1 + offset (beam theory, no twin run)."""
    return PlantModel(
        inertia=nominal_inertia(P),
        damping=damping,
        restorative=RestorativeMap(a=(stiffness, 0, 0, 0, 0), b=(stiffness, 0, 0, 0, 0), c=offset),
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
    # The rod of models/srm.toml; the twin's also sags under gravity (R(0) = mu g L^2 / 6).
    model = linear_model(offset=G0 if plant_kind == "twin" else 0.0)
    runs = []
    for _ in range(2):
        if plant_kind == "twin":
            plant = TwinPlant(Twin(seed=7))
        else:
            plant = OneDofPlant(
                model,
                hysteresis=bouc_wen(k_z=0.3 * K),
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
    # The applied moment is the law's, clipped to the actuator's range.
    assert np.array_equal(a.tau_applied, np.clip(a.tau, -plant.tau_limit, plant.tau_limit))
    assert np.all(np.abs(a.tau_applied) <= plant.tau_limit)
    # With a model of the right rod the loop tracks: the integrator never winds up to rho1.
    assert np.abs(a.xi).max() < 0.5 * BaselineGains().rho1
    assert a.rmse(measured=False, commanded=False) < 0.1  # the law tracks what it is given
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
    """The 1-DoF plant's element (the twin's Bouc-Wen, classic parameters) along x1 = sin t."""
    beta, gamma = 0.6, 0.4
    el = bouc_wen(k_z=1.0, beta=beta, gamma=gamma)
    w_max = (1.0 / (beta + gamma)) ** (1.0 / 1.0)  # (A / (beta + gamma))^(1/n)
    t = np.arange(0, 20, 1e-3)
    state = el.reset(np.zeros(1))
    ws = []
    for x in np.sin(t):
        el.advance(state, np.array([x]))
        w = float(el.restoring_moment(state)[0])  # z = k_z w with k_z = 1
        ws.append((x, w))
        assert abs(w) <= w_max + 1e-9
    xs, wss = np.array(ws).T
    up = wss[(np.abs(xs) < 0.01) & (np.cos(t) > 0)]
    down = wss[(np.abs(xs) < 0.01) & (np.cos(t) < 0)]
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


def test_twin_plant_converts_with_the_labs_gain_not_the_drawn_twins() -> None:
    """A perturbed twin (20% more gain) driven with the nominal robot's gamma: the command is
    tau / gamma_nominal, so the plant's moment is 20% above what the controller asked for."""
    nominal = load_params()
    twin = Twin(nominal.replace(pneumatics={"gain_efficiency": 1.2}), seed=0)
    plant = TwinPlant(twin, gamma=nominal.pneumatic_gain)
    assert twin.gamma == pytest.approx(1.2 * nominal.pneumatic_gain, rel=1e-6)
    plant.reset()
    tau = 0.5 * plant.tau_limit
    plant.step(tau)
    assert twin.command == pytest.approx(tau / nominal.pneumatic_gain)
    with pytest.raises(ValueError, match="gamma must be > 0"):
        TwinPlant(twin, gamma=0.0)
