"""The eq. 6-7 law about both axes (``BaselineController2D``) and Theorem 1's Lyapunov equation in
vector form: with diagonal, identical axes both are the planar ones, number for number."""

from __future__ import annotations

import math

import numpy as np
import pytest
from srm.control.baseline import (
    BaselineController,
    BaselineController2D,
    BaselineGains,
    ModelTables,
    PerAxisModel2D,
    error_matrix,
    error_matrix_2d,
    gain_pair,
    integral_error_matrix,
    integral_error_matrix_2d,
    interleave_axes,
    lyapunov_P,
    lyapunov_P_2d,
    sliding_matrices_2d,
    solve_lyapunov,
)
from srm.control.controller import (
    PerAxisEstimator2D,
    TrackingController2D,
    ZeroEstimator2D,
    make_controller_2d,
)
from srm.control.estimators import ZeroEstimator, oracle_for
from srm.control.loop import run_closed_loop_2d
from srm.control.plants import OneDofPlant, PairPlant2D, bouc_wen
from srm.control.references import circle_reference
from srm.twin.params import load_params
from srm.twin.twin import Twin2D

from tests.control.test_baseline import MODEL, MODEL_TABLES, K, rod_model

RATE = 25.0
GAINS = [
    BaselineGains(),
    BaselineGains(sliding="lyapunov", k_I=10.0),
    BaselineGains(rho1=0.5, eps=0.3),
]


class MatrixView:
    """A model seen only through its 2 x 2 matrices (duck-typed: M, C, D, R), as Reduction2D is:
    BaselineController2D then takes the matrix path."""

    def __init__(self, model: PerAxisModel2D) -> None:
        self.inner = model
        self.D = model.D

    def M(self, x1: np.ndarray) -> np.ndarray:
        return self.inner.M(x1)

    def C(self, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
        return self.inner.C(x1, x2)

    def R(self, x1: np.ndarray) -> np.ndarray:
        return self.inner.R(x1)


def random_inputs(seed: int, n: int = 2000) -> np.ndarray:
    """(n, 6, 2) samples of (x1, x2, r1, r2, r3, z) per axis; every 5th with |s| in the layer."""
    rng = np.random.default_rng(seed)
    xs = rng.normal(size=(n, 6, 2)) * np.array([1.0, 3.0, 1.0, 3.0, 50.0, 1e-3])[:, None]
    xs[::5, 1] = xs[::5, 3] + 1e-4 * rng.normal(size=(len(xs[::5]), 2))
    return xs


@pytest.mark.parametrize("gains", GAINS)
def test_identical_axes_are_the_planar_law_bit_for_bit(gains: BaselineGains) -> None:
    """PerAxisModel2D(m, m): each axis' tau, xi, s, kappa and a are the planar controller's on
    that axis' inputs, bit for bit, whatever the other axis does."""
    ctl = BaselineController2D(PerAxisModel2D(MODEL), gains, rate=RATE, tables=(MODEL_TABLES,) * 2)
    planar = [BaselineController(MODEL, gains, rate=RATE, tables=MODEL_TABLES) for _ in range(2)]
    for x1, x2, r1, r2, r3, z in random_inputs(1):
        tau = ctl.step(x1, x2, r1, r2, r3, z)
        for i, p in enumerate(planar):
            assert tau[i] == p.step(x1[i], x2[i], r1[i], r2[i], r3[i], z[i])
            assert (ctl.xi[i], ctl.s[i], ctl.kappa[i], ctl.a[i]) == (p.xi, p.s, p.kappa, p.a)


def test_each_axis_takes_its_own_model_and_gains() -> None:
    other = rod_model()
    ga, gb = BaselineGains(k_I=4.0), BaselineGains(k_I=10.0, sliding="lyapunov")
    ctl = BaselineController2D(PerAxisModel2D(MODEL, other), (ga, gb), rate=RATE)
    pa = BaselineController(MODEL, ga, rate=RATE)
    pb = BaselineController(other, gb, rate=RATE)
    for x1, x2, r1, r2, r3, z in random_inputs(2, 300):
        tau = ctl.step(x1, x2, r1, r2, r3, z)
        assert tau[0] == pa.step(x1[0], x2[0], r1[0], r2[0], r3[0], z[0])
        assert tau[1] == pb.step(x1[1], x2[1], r1[1], r2[1], r3[1], z[1])
    assert ctl.gains == (ga, gb) and gain_pair(None) == (BaselineGains(), BaselineGains())


def test_the_matrix_path_is_eq_6b_with_the_models_matrices() -> None:
    """A model seen only as matrices: tau = M(x1) a + C(x1, x2) x2 + D x2 + R(x1) + z, with a
    the per-axis eq. 6a; on a PerAxisModel2D it meets the per-axis path to rounding."""
    model = PerAxisModel2D(MODEL, rod_model())
    fast = BaselineController2D(model, GAINS[1], rate=RATE)
    slow = BaselineController2D(MatrixView(model), GAINS[1], rate=RATE)
    exact = BaselineController2D(model, GAINS[1], rate=RATE, exact=True)
    assert fast.per_axis and not slow.per_axis
    for x1, x2, r1, r2, r3, z in random_inputs(3, 300):
        x1 = np.clip(x1, -1.5, 1.5)  # inside RodInertia's table
        want = slow.step(x1, x2, r1, r2, r3, z)
        a = slow.a
        by_hand = model.M(x1) @ a + model.C(x1, x2) @ x2 + model.D @ x2 + model.R(x1) + z
        np.testing.assert_allclose(want, by_hand, rtol=1e-13, atol=1e-18)
        np.testing.assert_allclose(fast.step(x1, x2, r1, r2, r3, z), want, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(exact.step(x1, x2, r1, r2, r3, z), want, rtol=1e-9, atol=1e-15)


def test_a_coupled_constant_model_and_no_hat_z() -> None:
    """M and D as constant coupled 2 x 2 matrices, no C: tau = M a + D x2 + R(x1)."""

    class Coupled:
        M = np.array([[2.0e-5, 3.0e-6], [3.0e-6, 1.5e-5]])
        D = np.array([[1e-4, 2e-5], [2e-5, 8e-5]])

        def R(self, x1: np.ndarray) -> np.ndarray:
            return np.array([0.01 * x1[0] + 0.002 * x1[1], 0.012 * x1[1]])

    ctl = BaselineController2D(Coupled(), rate=RATE)
    x1, x2, r1, r2, r3 = (0.3, -0.1), (0.5, 0.2), (0.25, 0.0), (0.4, 0.3), (1.0, -2.0)
    tau = ctl.step(x1, x2, r1, r2, r3)
    m = Coupled()
    np.testing.assert_allclose(tau, m.M @ ctl.a + m.D @ np.array(x2) + m.R(np.array(x1)))
    g = BaselineGains()
    e1, e2 = np.subtract(x1, r1), np.subtract(x2, r2)
    s = g.s_lambda * e1 + e2
    a = -g.k_P * e1 - g.k_D * e2 + np.array(r3) - g.rho2 * np.sign(s)  # |s| > eps: kappa = rho2
    np.testing.assert_allclose(ctl.a, a, rtol=1e-14)
    np.testing.assert_allclose(ctl.xi, (1 / RATE) * g.k_I * s, rtol=1e-14)


def test_zero_error_is_the_inverse_dynamics_of_the_2d_twins_reduction() -> None:
    """On the reference (e = 0, xi = 0), eq. 6 with the 2-DoF twin's true reduction is the
    feed-forward M(r1) r3 + C(r1, r2) r2 + D r2 + R(r1) + z (Reduction2D: coupled M and C)."""
    reduction = Twin2D(load_params(), seed=0, approximate_2d=True).reduction
    ctl = BaselineController2D(reduction, rate=RATE)
    r1, r2, r3, z = np.array([0.4, -0.3]), np.array([-0.7, 0.5]), np.array([3.0, 1.0]), (2e-4, 0)
    tau = ctl.step(r1, r2, r1, r2, r3, z)
    ff = reduction.M(r1) @ r3 + reduction.C(r1, r2) @ r2 + reduction.D @ r2 + reduction.R(r1)
    np.testing.assert_allclose(tau, ff + np.array(z), rtol=1e-12)
    m = reduction.M(r1)
    assert abs(m[0, 1]) > 1e-3 * m[0, 0]  # bent about both axes, the inertia couples them


# --- Theorem 1: the Lyapunov equation in vector form -----------------------------------------
@pytest.mark.parametrize("k_p, k_d", [(1e3, 1.0), (4.0, 10.0), (1.0, 1e-3), (1e6, 3.0)])
@pytest.mark.parametrize("q", [np.eye(2), np.array([[2.0, 0.3], [0.3, 0.5]])])
def test_vector_lyapunov_with_identical_axes_is_the_planar_one(k_p, k_d, q) -> None:
    """Diagonal gains, Q acting alike on each axis: A (4 x 4) and P are the planar A and P on
    each axis, interleaved, and s = B^T P e the planar s per axis."""
    a4 = error_matrix_2d(k_p, k_d)
    np.testing.assert_array_equal(a4, interleave_axes(error_matrix(k_p, k_d)))
    p4 = lyapunov_P_2d(k_p, k_d, interleave_axes(q))
    p2 = lyapunov_P(k_p, k_d, q)
    scale = np.abs(p2).max()
    np.testing.assert_allclose(p4, interleave_axes(p2), rtol=0, atol=1e-12 * scale)
    residual = a4.T @ p4 + p4 @ a4 + interleave_axes(q)
    assert np.abs(residual).max() <= 1e-9 * max(np.abs(a4.T @ p4).max(), 1.0)
    assert np.array_equal(p4, p4.T) and np.linalg.eigvalsh(p4).min() > 0
    w1, w2 = sliding_matrices_2d(p4)
    g = BaselineGains(k_P=k_p, k_D=k_d, sliding="lyapunov", Q=tuple(q.ravel()))
    np.testing.assert_allclose(np.diag(w1), g.s_weights[0], rtol=1e-12)
    np.testing.assert_allclose(np.diag(w2), g.s_weights[1], rtol=1e-12)
    assert np.abs(w1 - np.diag(np.diag(w1))).max() <= 1e-12 * scale


def test_vector_lyapunov_per_axis_and_coupled_gains() -> None:
    p4 = lyapunov_P_2d((1e3, 4.0), (1.0, 10.0))
    np.testing.assert_allclose(
        p4, interleave_axes(lyapunov_P(1e3, 1.0), lyapunov_P(4.0, 10.0)), atol=1e-12 * p4.max()
    )
    k_p = np.array([[1e3, 200.0], [200.0, 800.0]])  # coupled, symmetric positive definite
    a4 = error_matrix_2d(k_p, 2.0)
    p = lyapunov_P_2d(k_p, 2.0)
    assert np.abs(a4.T @ p + p @ a4 + np.eye(4)).max() <= 1e-9 * np.abs(a4.T @ p).max()
    assert np.linalg.eigvalsh(p).min() > 0
    with pytest.raises(ValueError, match="not Hurwitz"):
        lyapunov_P_2d(1e3, (1.0, -0.5))  # negative damping on b
    with pytest.raises(ValueError, match="not Hurwitz"):
        lyapunov_P_2d(-1.0, 1.0)


@pytest.mark.parametrize("k_i", [4.0, 10.0])
def test_the_integral_error_system_is_the_planar_one_per_axis(k_i: float) -> None:
    """With the integrator: the 3-state planar system has the characteristic polynomial
    p^3 + k_D p^2 + (k_P + k_I) p + k_I lambda; the 6-state 2-D one is it on each axis, and so is
    its Lyapunov P."""
    g = BaselineGains(k_I=k_i)
    a3 = integral_error_matrix(g)
    np.testing.assert_allclose(np.poly(a3), [1, g.k_D, g.k_P + k_i, k_i * g.s_lambda], rtol=1e-9)
    a6 = integral_error_matrix_2d(g)
    np.testing.assert_array_equal(a6, interleave_axes(a3))
    p6, p3 = solve_lyapunov(a6), solve_lyapunov(a3)
    # to rounding of a badly conditioned solve (k_I = 10 lies 1 % inside the Routh bound, P up to
    # 1e5): 4e-11 relative reached
    np.testing.assert_allclose(p6, interleave_axes(p3), rtol=0, atol=1e-9 * np.abs(p3).max())
    assert np.linalg.eigvalsh(p6).min() > 0
    # Hurwitz iff k_D (k_P + k_I) > k_I lambda: the paper's k_I = 10 has 1 % to spare
    assert g.k_D * (g.k_P + k_i) > k_i * g.s_lambda


def test_an_integral_gain_past_the_routh_bound_has_no_lyapunov_function() -> None:
    g = BaselineGains(k_I=10.2)  # k_D (k_P + k_I) = 1010.2 < k_I lambda = 1020
    with pytest.raises(ValueError, match="not Hurwitz"):
        solve_lyapunov(integral_error_matrix_2d((BaselineGains(), g)))


@pytest.mark.parametrize("sliding", ["paper", "lyapunov"])
def test_perfect_knowledge_tracks_a_circle_on_both_axes(sliding: str) -> None:
    """Theorem 1 item 3 on both axes: eq. 1 + Bouc-Wen per axis (PairPlant2D), hat z = true z
    (an oracle per axis) -> the error of a circle decays on both axes. At 1 kHz (the theorem is
    continuous time); 12 s, the last 2 s below 1 % of the start's error on each axis."""
    rate = 1000.0
    plants = [
        OneDofPlant(MODEL, hysteresis=bouc_wen(k_z=0.3 * K), rate=rate, substeps=1, x0=(0.3, 0))
        for _ in range(2)
    ]
    plant = PairPlant2D(*plants)
    ref = circle_reference(0.5, 1 / 7, duration=12.0, rate=rate)
    est = PerAxisEstimator2D(oracle_for(plants[0]), oracle_for(plants[1]), name="oracle")
    base = BaselineController2D(PerAxisModel2D(MODEL), BaselineGains(sliding=sliding), rate=rate)
    res = run_closed_loop_2d(plant, TrackingController2D(base, est), ref)
    assert not res.diverged and res.scheme == "oracle"
    e = res.error
    assert np.abs(res.z_true).max(axis=0).min() > 0.5 * 0.3 * K  # hysteresis on both axes
    final = np.sqrt(np.mean(e[-int(2 * rate) :] ** 2, axis=0))
    assert np.all(final < 0.01 * np.abs(e).max(axis=0))


def test_zero_estimator_and_make_controller_2d() -> None:
    ctl = make_controller_2d("baseline", PerAxisModel2D(MODEL), gains=BaselineGains(k_I=10.0))
    assert isinstance(ctl.estimator, ZeroEstimator2D) and ctl.name == "baseline"
    assert ctl.baseline.gains[0].k_I == 10.0
    tau = ctl.step(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2))
    np.testing.assert_array_equal(ctl.z_hat, [0.0, 0.0])
    assert tau.shape == (2,)
    est = PerAxisEstimator2D(ZeroEstimator(), ZeroEstimator(), name="low_omega")
    lo = make_controller_2d("low_omega", PerAxisModel2D(MODEL), estimators={"low_omega": est})
    assert lo.estimator is est and lo.name == "low_omega"
    with pytest.raises(ValueError, match="scheme must be one of"):
        make_controller_2d("multi_band", PerAxisModel2D(MODEL))
    with pytest.raises(ValueError, match="needs the reference"):
        make_controller_2d("multi_modal", PerAxisModel2D(MODEL))
    with pytest.raises(ValueError, match="needs an estimator 'high_omega'"):
        make_controller_2d("high_omega", PerAxisModel2D(MODEL))
    with pytest.raises(ValueError, match="two estimator objects"):
        z = ZeroEstimator()
        PerAxisEstimator2D(z, z)


def test_reset_clears_both_integrators() -> None:
    ctl = BaselineController2D(PerAxisModel2D(MODEL), rate=RATE, tables=(MODEL_TABLES,) * 2)
    for _ in range(5):
        ctl.step((0.1, -0.2), (0, 0), (0, 0), (0, 0), (0, 0))
    assert np.all(ctl.xi != 0.0)
    ctl.reset()
    assert np.all(ctl.xi == 0.0)


class NoR:
    M = np.eye(2)
    D = np.eye(2)


class BadM:
    M = np.eye(3)
    D = np.eye(2)

    def R(self, x1: np.ndarray) -> np.ndarray:
        return np.zeros(2)


class BadR:
    M = np.eye(2)
    D = 1.0

    def R(self, x1: np.ndarray) -> np.ndarray:
        return np.zeros(3)


class BadD(BadR):
    D = np.ones(3)

    def R(self, x1: np.ndarray) -> np.ndarray:
        return np.zeros(2)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: BaselineController2D(PerAxisModel2D(MODEL), rate=0.0), "rate"),
        (lambda: BaselineController2D(PerAxisModel2D(MODEL), gains=(BaselineGains(),)), "pair"),
        (lambda: BaselineController2D(PerAxisModel2D(MODEL), gains="paper"), "gains"),
        (lambda: BaselineController2D(NoR()), "has no R"),
        (lambda: BaselineController2D(BadM()), r"model\.M must be 2 x 2"),
        (lambda: BaselineController2D(BadR()), r"model\.R\(x1\) must be \(2,\)"),
        (lambda: BaselineController2D(BadD()), r"model\.D must be"),
        (
            lambda: BaselineController2D(
                MatrixView(PerAxisModel2D(MODEL)), tables=(MODEL_TABLES,) * 2
            ),
            "PerAx",
        ),
        (lambda: PerAxisModel2D(MODEL).R((0.1, math.nan)), "x1 must be two finite"),
        (lambda: interleave_axes(np.eye(2), np.eye(3)), "one shape"),
        (lambda: error_matrix_2d(np.ones(3), 1.0), "k_P must be"),
        (lambda: error_matrix_2d(1.0, math.inf), "k_D must be"),
        (lambda: solve_lyapunov(np.ones((2, 3))), "square"),
        (lambda: solve_lyapunov(-np.eye(2), np.array([[1.0, 2.0], [2.0, 1.0]])), "Q must be"),
        (lambda: solve_lyapunov(-np.eye(2), np.eye(3)), "Q must be"),
        (lambda: sliding_matrices_2d(np.eye(2)), "P must be 4 x 4"),
    ],
)
def test_bad_inputs_give_clear_errors(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_model_tables_are_shared_when_the_axes_share_a_model() -> None:
    ctl = BaselineController2D(PerAxisModel2D(MODEL), rate=RATE)
    assert ctl.axes[0].tables is ctl.axes[1].tables
    other = BaselineController2D(PerAxisModel2D(MODEL, rod_model()), rate=RATE)
    assert other.axes[0].tables is not other.axes[1].tables
    assert isinstance(other.axes[1].tables, ModelTables)
