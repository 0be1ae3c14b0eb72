"""Baseline law, eq. 6-7: Lyapunov P, the projection integrator, kappa, gains, Theorem 1 item 3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from srm.control.baseline import (
    BaselineController,
    BaselineGains,
    ModelTables,
    error_matrix,
    kappa,
    lyapunov_P,
    project,
)
from srm.control.controller import TrackingController
from srm.control.estimators import ZeroEstimator, oracle_for
from srm.control.loop import run_closed_loop
from srm.control.plants import OneDofPlant, bouc_wen
from srm.control.references import sine_reference
from srm.sysid.inertia import RodInertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap

# A 60 mm silicone rod like models/srm.toml: mu = 0.172 kg/m, E I / L = 0.0129 N m/rad.
MU, LENGTH, K = 0.1716, 0.06, 0.0129


def rod_model() -> PlantModel:
    """An asymmetric eq. 2 map (stiffening, a gravity offset c) on the CC rod inertia."""
    return PlantModel(
        inertia=RodInertia(mass_per_length=MU, length=LENGTH),
        damping=1.9e-5,
        restorative=RestorativeMap(
            a=(K, 0.03 * K, 0.1 * K, 0.0, 0.0), b=(K, 0.05 * K, 0.12 * K, 0.0, 0.01 * K), c=1e-3
        ),
    )


MODEL = rod_model()
MODEL_TABLES = ModelTables.from_model(MODEL)


@pytest.mark.parametrize("k_p, k_d", [(1e3, 1.0), (4.0, 10.0), (1.0, 1e-3), (1e6, 3.0)])
@pytest.mark.parametrize("q", [np.eye(2), np.array([[2.0, 0.3], [0.3, 0.5]])])
def test_lyapunov_P_solves_the_equation_and_is_spd(k_p: float, k_d: float, q: np.ndarray) -> None:
    p = lyapunov_P(k_p, k_d, q)
    a = error_matrix(k_p, k_d)
    residual = a.T @ p + p @ a + q
    assert np.abs(residual).max() <= 1e-9 * max(np.abs(a.T @ p).max(), np.abs(q).max())
    assert np.array_equal(p, p.T)
    assert np.linalg.eigvalsh(p).min() > 0


def test_lyapunov_sliding_variable_is_B_transpose_P_e() -> None:
    g = BaselineGains(sliding="lyapunov", Q=(2.0, 0.0, 0.0, 1.0))
    p = lyapunov_P(g.k_P, g.k_D, np.diag([2.0, 1.0]))
    assert g.s_weights == pytest.approx((p[1, 0], p[1, 1]), rel=1e-14)
    assert BaselineGains().s_weights == (100.0, 1.0)  # the paper's s = e2 + 100 e1


@settings(max_examples=200, deadline=None)
@given(
    steps=st.lists(
        st.floats(min_value=-1e12, max_value=1e12, allow_nan=False), min_size=1, max_size=60
    ),
    rho1=st.floats(min_value=1e-6, max_value=1e6),
    k_i=st.floats(min_value=1e-6, max_value=1e6),
    rate=st.floats(min_value=1.0, max_value=1e4),
)
def test_projection_keeps_xi_within_rho1(
    steps: list[float], rho1: float, k_i: float, rate: float
) -> None:
    """Eq. 7a discretised: whatever the tracking errors, |xi| <= rho1 at every sample."""
    ctl = BaselineController(
        MODEL, BaselineGains(k_I=k_i, rho1=rho1), rate=rate, tables=MODEL_TABLES
    )
    for e1 in steps:
        ctl.step(e1 * 1e-9, e1, 0.0, 0.0, 0.0)
        assert abs(ctl.xi) <= rho1


@given(
    xi=st.floats(min_value=-10.0, max_value=10.0),
    inc=st.floats(min_value=-100.0, max_value=100.0),
)
def test_projection_freezes_outward_and_moves_inward(xi: float, inc: float) -> None:
    rho1 = 5.0
    xi = max(-rho1, min(rho1, xi))
    out = project(xi, inc, rho1)
    assert -rho1 <= out <= rho1
    if (xi == rho1 and inc >= 0) or (xi == -rho1 and inc <= 0):
        assert out == xi  # 7a's first two cases: xi' = 0
    elif abs(xi + inc) <= rho1:
        assert out == xi + inc  # third case: xi' = k_I s


def test_kappa_is_a_saturated_high_gain() -> None:
    for s in (-3.0, -1e-3, 0.0, 2e-3, 0.5):
        k = kappa(s, 2.0, 1e-2)
        assert abs(k) <= 2.0
        if abs(s) >= 1e-2:
            assert k == math.copysign(2.0, s)
        else:
            assert k == pytest.approx(2.0 * s / 1e-2)


@pytest.mark.parametrize("name", ["k_P", "k_D", "k_I", "rho1", "rho2", "eps", "s_lambda"])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_gains_give_clear_errors(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=rf"BaselineGains\.{name} must be"):
        BaselineGains(**{name: bad})


def test_bad_sliding_and_q_rejected() -> None:
    with pytest.raises(ValueError, match="sliding"):
        BaselineGains(sliding="pid")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="positive definite"):
        BaselineGains(Q=(1.0, 2.0, 2.0, 1.0))
    with pytest.raises(ValueError, match="rate"):
        BaselineController(rod_model(), rate=0.0)


def test_paper_defaults() -> None:
    g = BaselineGains()
    assert (g.k_P, g.k_D, g.k_I, g.rho1, g.rho2, g.sliding) == (1e3, 1.0, 4.0, 1e3, 1.0, "paper")


def test_fast_tables_match_the_model() -> None:
    """The float hot path (tables + Horner) equals the PlantModel's own M, C, D, R."""
    model = rod_model()
    tables = ModelTables.from_model(model)
    rng = np.random.default_rng(0)
    for x1, x2 in zip(rng.uniform(-1.5, 1.5, 200), rng.uniform(-5, 5, 200), strict=True):
        m, h = tables.terms(float(x1), float(x2))
        m_ref = float(model.M(x1))
        h_ref = float(model.C(x1, x2)) * x2 + model.D * x2 + float(model.R(x1))
        assert m == pytest.approx(m_ref, rel=1e-12)
        assert h == pytest.approx(h_ref, rel=1e-10, abs=1e-15)
    fast = BaselineController(model)
    slow = BaselineController(model, exact=True)
    for x1 in rng.uniform(-1, 1, 50):
        args = (float(x1), 0.3, 0.2, 0.1, -0.5, 1e-4)
        assert fast.step(*args) == pytest.approx(slow.step(*args), rel=1e-10)


@pytest.mark.parametrize(
    "gains",
    [
        BaselineGains(),
        BaselineGains(sliding="lyapunov", k_I=10.0),
        BaselineGains(rho1=0.5, eps=0.3),
    ],
)
def test_step_is_eq_6_7_in_floats_operation_for_operation(gains: BaselineGains) -> None:
    """step() is bitwise the written-out law: kappa's branch, eq. 6a's order, the clipped xi."""
    rate = 25.0
    ctl = BaselineController(MODEL, gains, rate=rate, tables=MODEL_TABLES)
    w1, w2 = gains.s_weights
    dt_ki = (1.0 / rate) * float(gains.k_I)
    rng = np.random.default_rng(1)
    xs = rng.normal(size=(3000, 6)) * np.array([1.0, 3.0, 1.0, 3.0, 50.0, 1e-3])
    xs[::5, 1] = xs[::5, 3] + 1e-4 * rng.normal(size=len(xs[::5]))  # |s| inside the layer
    xi = 0.0
    for x1, x2, r1, r2, r3, z in xs.tolist():
        e1, e2 = x1 - r1, x2 - r2
        s = w1 * e1 + w2 * e2
        k = gains.rho2 * s / (abs(s) if abs(s) > gains.eps else gains.eps)
        a = -gains.k_P * e1 - gains.k_D * e2 + r3 - xi - k
        m, h = MODEL_TABLES.terms(x1, x2)
        v = xi + dt_ki * s
        assert ctl.step(x1, x2, r1, r2, r3, z) == m * a + h + z
        xi = gains.rho1 if v > gains.rho1 else (-gains.rho1 if v < -gains.rho1 else v)
        assert (ctl.xi, ctl.s, ctl.kappa, ctl.a) == (xi, s, k, a)


def test_zero_error_gives_the_inverse_dynamics_of_the_reference() -> None:
    """On the reference (e = 0, xi = 0) eq. 6 is the feed-forward M r3 + C r2 + D r2 + R + z."""
    model = rod_model()
    ctl = BaselineController(model)
    r1, r2, r3, z = 0.4, -0.7, 3.0, 2e-4
    tau = ctl.step(r1, r2, r1, r2, r3, z)
    expected = float(model.M(r1)) * r3 + float(model.C(r1, r2)) * r2 + model.D * r2
    expected += float(model.R(r1)) + z
    assert tau == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("sliding", ["paper", "lyapunov"])
def test_perfect_knowledge_tracking_error_converges(sliding: str) -> None:
    """Theorem 1 item 3: true plant = model + Bouc-Wen z, hat z = true z -> e -> 0.

    At 1 kHz (the theorem is continuous time; see test_sampling_error_shrinks_with_rate).
    """
    rate = 1000.0
    model = rod_model()
    plant = OneDofPlant(model, hysteresis=bouc_wen(k_z=0.3 * K), rate=rate, substeps=1, x0=(0.3, 0))
    ref = sine_reference(0.5, 1 / 7, duration=40.0, rate=rate)
    ctl = TrackingController(
        BaselineController(model, BaselineGains(sliding=sliding), rate=rate), oracle_for(plant)
    )
    res = run_closed_loop(plant, ctl, ref)
    e = res.error
    assert not res.diverged
    assert np.abs(res.z_true).max() > 0.5 * 0.3 * K  # the hysteresis is really there
    final = np.sqrt(np.mean(e[-int(5 * rate) :] ** 2))
    assert final < 0.01 * abs(e[0])


def test_sampling_error_shrinks_with_rate() -> None:
    """The ultimate error under perfect knowledge comes from the zero-order hold: it falls with
    the control rate."""
    model = rod_model()
    finals = []
    for rate in (25.0, 100.0, 400.0):
        plant = OneDofPlant(
            model, hysteresis=bouc_wen(k_z=0.3 * K), rate=rate, substeps=round(1000 / rate)
        )
        ref = sine_reference(0.5, 1 / 7, duration=28.0, rate=rate)
        ctl = TrackingController(BaselineController(model, rate=rate), oracle_for(plant))
        e = run_closed_loop(plant, ctl, ref).error
        finals.append(np.sqrt(np.mean(e[-int(7 * rate) :] ** 2)))
    assert finals[0] > finals[1] > finals[2]


def test_integral_action_removes_a_constant_model_error() -> None:
    """With hat z = 0 and hat R off by a constant moment, the integrator xi takes the bias up."""
    model = rod_model()
    biased = PlantModel(
        inertia=model.inertia,
        damping=model.damping,
        restorative=RestorativeMap(a=model.restorative.a, b=model.restorative.b, c=0.0),
    )
    rate = 200.0
    plant = OneDofPlant(model, rate=rate, substeps=5)
    ref = sine_reference(0.0, 0.1, duration=30.0, rate=rate, offset=0.3)  # a set point
    ctl = TrackingController(BaselineController(biased, rate=rate), ZeroEstimator())
    res = run_closed_loop(plant, ctl, ref)
    # the bias c = 1e-3 N m needs xi = -c / M ~ -540 rad/s^2, within rho1 = 1e3
    assert res.xi[-1] == pytest.approx(-1e-3 / float(model.M(0.3)), rel=0.02)
    assert abs(res.error[-1]) < 1e-3 < abs(res.error[0])
