"""Eq. 5 in vector form (``reconstruct_hysteresis_2d``) and the 2-DoF training data: open-loop runs
of Twin2D under a 2-D excitation, their data set and its files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from srm.learn.dataset import run_seeds
from srm.learn.dataset2d import (
    FEATURES_2D,
    RUN_ARRAYS,
    Dataset2D,
    applied_moment_2d,
    band_excitation_2d,
    generate_dataset_2d,
    load_dataset_2d,
    run_seeds_2d,
    save_dataset_2d,
    simulate_run_2d,
)
from srm.learn.targets import (
    nrmse,
    reconstruct_hysteresis,
    reconstruct_hysteresis_2d,
    window_mean,
)
from srm.sysid.inertia import RodInertia, nominal_inertia
from srm.sysid.plant import PlantModel
from srm.sysid.plant2d import PlantModel2D, RodInertia2D
from srm.sysid.static_map import RestorativeMap

from tests.learn.test_dataset import _reseal, assert_flipped_bits_are_refused

RATE = 25.0  # Hz


# --- eq. 5 in vector form ----------------------------------------------------------------------


def _planar(mass: float, damping: float, k: float) -> PlantModel:
    return PlantModel(
        inertia=RodInertia(mass_per_length=mass, length=0.5),
        damping=damping,
        restorative=RestorativeMap(a=(k, 0.3, 0.5, 0.0, 0.0), b=(k, -0.2, 0.8, 0.0, 0.0), c=0.05),
    )


class Diagonal2D:
    """Two planar plants as one diagonal 2-D model (hat M, hat C, hat D diagonal)."""

    def __init__(self, a: PlantModel, b: PlantModel) -> None:
        self.axes = (a, b)

    @staticmethod
    def _diag(va: np.ndarray, vb: np.ndarray) -> np.ndarray:
        out = np.zeros((*np.shape(va), 2, 2))
        out[..., 0, 0], out[..., 1, 1] = va, vb
        return out

    def M(self, x1):
        return self._diag(self.axes[0].M(x1[..., 0]), self.axes[1].M(x1[..., 1]))

    def C(self, x1, x2):
        a, b = self.axes
        return self._diag(a.C(x1[..., 0], x2[..., 0]), b.C(x1[..., 1], x2[..., 1]))

    @property
    def D(self):
        return np.diag([p.D for p in self.axes])

    def R(self, x1):
        return np.stack([p.R(x1[..., i]) for i, p in enumerate(self.axes)], axis=-1)


def _signals(shape, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(shape[-2]) / RATE
    phase = rng.uniform(0, 6, (*shape[:-2], 1, 2))
    x1 = 0.4 * np.sin(0.7 * t[:, None] + phase) + 0.01 * rng.standard_normal(shape)
    x2 = 0.3 * np.cos(0.7 * t[:, None] + phase) + 0.02 * rng.standard_normal(shape)
    tau = 0.01 * rng.standard_normal(shape)
    return x1, x2, tau


@pytest.mark.parametrize("form", ["paper", "filtered"])
def test_with_a_diagonal_model_each_axis_is_the_planar_eq5_bit_for_bit(form):
    pa, pb = _planar(10.0, 0.1, 2.0), _planar(7.0, 0.05, 1.2)
    x1, x2, tau = _signals((3, 120, 2))
    z = reconstruct_hysteresis_2d(x1, x2, tau, Diagonal2D(pa, pb), rate=RATE, window=8, form=form)
    assert z.shape == (3, 120, 2)
    for i, p in enumerate((pa, pb)):
        ref = reconstruct_hysteresis(
            x1[..., i], x2[..., i], tau[..., i], p, rate=RATE, window=8, form=form
        )
        np.testing.assert_array_equal(z[..., i], ref)


def test_the_identified_model_without_c_is_eq5_per_axis_along_axis_a():
    """PlantModel2D (no hat C) on a path with theta_b = 0: hat M = diag(M, M_perp), so axis a is
    the planar eq. 5 with the same rod, hat D_a and hat R_a but no centrifugal term."""
    params_rod = RodInertia(mass_per_length=10.0, length=0.5)
    k = (2.0, 0.3, 0.5, 0.0, 0.0)
    plant = PlantModel2D(
        inertia=RodInertia2D(params_rod),
        damping=(0.1, 0.2),
        gamma=(0.0075, 0.0075),
        restorative=(RestorativeMap(a=k, b=k, c=0.0), RestorativeMap(a=k, b=k, c=0.0)),
    )
    x1, x2, tau = _signals((200, 2))
    x1[:, 1] = x2[:, 1] = 0.0
    z = reconstruct_hysteresis_2d(x1, x2, tau, plant, rate=RATE, form="filtered")

    class NoC(PlantModel):
        def C(self, x1, x2):
            return np.zeros_like(np.asarray(x1, dtype=float))

    planar = NoC(inertia=params_rod, damping=0.1, restorative=plant.restorative[0])
    ref = reconstruct_hysteresis(x1[:, 0], x2[:, 0], tau[:, 0], planar, rate=RATE, form="filtered")
    np.testing.assert_allclose(z[:, 0], ref, rtol=0, atol=1e-15 * np.abs(ref).max())


def test_eq5_vector_form_recovers_a_known_z_through_coupled_inertia():
    """A synthetic 2-DoF plant with a full hat M (off-diagonal inertia) and a rate-independent z
    per axis: the filtered vector form recovers the span mean of z (measured NRMSE 5e-4 and 6e-4),
    a diagonal M in its place does not (0.08, 0.04)."""
    m = np.array([[0.06, 0.02], [0.02, 0.05]])
    d = np.diag([0.1, 0.08])
    k = np.array([2.0, 1.5])

    class Coupled:
        D = d

        def M(self, x1):
            return np.broadcast_to(m, (*np.shape(x1)[:-1], 2, 2))

        def R(self, x1):
            return k * x1

    def tau(t):  # (..., 2) N m
        t = np.asarray(t, dtype=float)[..., None]
        own = np.array([1.0, 0.6]) * np.sin(2 * np.pi * np.array([0.15, 0.4]) * t + [0.0, 1.0])
        return own + np.array([0.3, -0.2]) * np.sin(2 * np.pi * 0.23 * t)

    def f(t, s):
        x1, x2, z = s[:2], s[2:4], s[4:]
        acc = np.linalg.solve(m, tau(t) - d @ x2 - k * x1 - z)
        return np.concatenate([x2, acc, 1.5 * x2 - 3.0 * np.abs(x2) * z])

    times = np.arange(round(40 * RATE)) / RATE
    sol = solve_ivp(f, (0, times[-1]), np.zeros(6), t_eval=times, rtol=1e-7, atol=1e-9)
    assert sol.success
    x1, x2, z = sol.y[:2].T, sol.y[2:4].T, sol.y[4:].T
    taus = tau(times)
    inner = slice(250, -5)
    z_star = reconstruct_hysteresis_2d(x1, x2, taus, Coupled(), rate=RATE, form="filtered")
    diag = Coupled()
    diag.M = lambda x1: np.broadcast_to(np.diag(np.diag(m)), (*np.shape(x1)[:-1], 2, 2))
    z_diag = reconstruct_hysteresis_2d(x1, x2, taus, diag, rate=RATE, form="filtered")
    ref = window_mean(z.T).T
    for i in range(2):
        good = nrmse(z_star[inner, i], ref[inner, i])
        assert good < 0.005
        assert nrmse(z_diag[inner, i], ref[inner, i]) > 10 * good


def test_eq5_vector_form_checks_its_inputs():
    pa = _planar(10.0, 0.1, 2.0)
    x = np.zeros((30, 2))
    with pytest.raises(ValueError, match="share a shape"):
        reconstruct_hysteresis_2d(x, x, x[:, :1], Diagonal2D(pa, pa), rate=RATE)
    with pytest.raises(ValueError, match="form must be one of"):
        reconstruct_hysteresis_2d(x, x, x, Diagonal2D(pa, pa), rate=RATE, form="x")


# --- runs of Twin2D and the data set -----------------------------------------------------------


def _plant2d(params, gamma) -> PlantModel2D:
    k = (0.0087, 0.001, 0.0, 0.0, 0.0)
    return PlantModel2D(
        inertia=RodInertia2D(nominal_inertia(params)),
        damping=(5e-5, 5.1e-5),
        gamma=(float(gamma[0]), float(gamma[1])),
        restorative=(RestorativeMap(a=k, b=k, c=0.003), RestorativeMap(a=k, b=k, c=0.0)),
    )


@pytest.fixture(scope="module")
def generated():
    from srm.twin.params import load_params

    params = load_params()
    plant = _plant2d(params, (0.0075, 0.0075))
    ds = generate_dataset_2d(
        params,
        plant,
        band="low_omega",
        kind="rotating_plane",
        n_runs=2,
        n_held_out=1,
        duration=6.0,
        seed=4,
    )
    return params, plant, ds


def test_runs_are_twin2d_runs_of_their_seeds(generated):
    params, plant, ds = generated
    assert ds.x1.shape == (2, 150, 2) and ds.kind == "rotating_plane" and ds.excitation == "step"
    seeds = run_seeds_2d(4, "low_omega", "rotating_plane", 2)
    assert ds.twin_seeds == tuple(s[0] for s in seeds)
    assert ds.excitation_seeds == tuple(s[1] for s in seeds)
    ts, es = seeds[1]
    run = simulate_run_2d(
        params,
        band="low_omega",
        kind="rotating_plane",
        n_samples=150,
        twin_seed=ts,
        excitation_seed=es,
    )
    for key in ("command", "tau", "x1", "x2", "z_true", "tau_true"):
        np.testing.assert_array_equal(getattr(ds, key)[1], run[key], err_msg=key)
    command = band_excitation_2d(
        "low_omega", "rotating_plane", 150, rate=RATE, rng=np.random.default_rng(es)
    )
    np.testing.assert_array_equal(ds.command[1], command)
    np.testing.assert_array_equal(ds.tau, np.asarray(ds.gamma) * ds.command)
    z = reconstruct_hysteresis_2d(
        ds.x1, ds.x2, applied_moment_2d(ds.tau), plant, rate=RATE, form="filtered"
    )
    np.testing.assert_array_equal(ds.z_star, z)
    np.testing.assert_array_equal(ds.z_true_rel, ds.z_true)  # no branch centre given
    assert not ds.branch_centre
    # the twin moved about both axes, and its element carries a moment about each
    assert np.all(np.ptp(ds.x1, axis=1) > 0.05) and np.all(np.ptp(ds.z_true, axis=1) > 0)
    assert np.isfinite(ds.z_star).all()


def test_seeds_are_the_planar_scheme_apart_from_planar_runs_and_kinds():
    a = run_seeds_2d(4, "low_omega", "per_axis", 3)
    b = run_seeds_2d(4, "low_omega", "rotating_plane", 3)
    planar = run_seeds(4, "low_omega", 3)
    assert len(set(a) | set(b) | set(planar)) == 9
    assert a == run_seeds_2d(4, "low_omega", "per_axis", 3)
    root = np.random.SeedSequence([4, 0, 2, 0])  # the scheme of dataset.run_seeds, spawned
    assert a[0] == tuple(int(v) for v in root.spawn(1)[0].generate_state(2))
    with pytest.raises(ValueError, match="kind"):
        run_seeds_2d(4, "low_omega", "spiral", 3)


def test_features_and_normalisation(generated):
    _, _, ds = generated
    f = ds.features(FEATURES_2D)
    assert f.shape == (2, 150, 6)
    np.testing.assert_array_equal(f[..., 0], ds.x1[..., 0])
    np.testing.assert_array_equal(f[..., 3], ds.x2[..., 1])
    np.testing.assert_array_equal(f[:, 1:, 5], ds.tau[:, :-1, 1])
    assert np.all(f[:, 0, 4:] == 0)
    train = ds.features(FEATURES_2D, ds.train_runs).reshape(-1, 6)
    np.testing.assert_allclose(ds.normalisation["mean"], train.mean(axis=0))
    assert ds.normalisation["response_scale"] == 1e4
    with pytest.raises(ValueError, match="unknown feature"):
        ds.features(("x1",))
    mask = ds.transient_mask(before=2, after=5)
    jumps = np.flatnonzero(np.any(np.diff(ds.command[0], axis=0) != 0, axis=-1)) + 1
    assert jumps.size > 0 and all(mask[0, k - 2 : k + 5].all() for k in jumps)
    report = ds.reconstruction_report()
    assert {"vs_z_true_a", "vs_z_true_rel_settled_b", "settled_fraction"} <= set(report)


def _small(seed: int = 0, runs: int = 3, n: int = 120) -> Dataset2D:
    rng = np.random.default_rng(seed)
    arr = {k: rng.standard_normal((runs, n, 2)) for k in RUN_ARRAYS if k not in ("command", "tau")}
    command = np.repeat(rng.uniform(-2, 2, (runs, n // 40, 2)), 40, axis=1)
    return Dataset2D(
        band="low_omega",
        kind="per_axis",
        excitation="step",
        rate=RATE,
        gamma=(0.0075, 0.0074),
        command=command,
        tau=np.array([0.0075, 0.0074]) * command,
        twin_seeds=tuple(range(runs)),
        excitation_seeds=tuple(range(10, 10 + runs)),
        held_out=(runs - 1,),
        plant={"damping": [1e-5, 1e-5]},
        params_digest="0123456789abcdef",
        eq5_window=8,
        **arr,
    )


def test_round_trip(tmp_path, generated):
    _, plant, ds = generated
    npz, meta = save_dataset_2d(ds, tmp_path / "low_omega_2d")
    assert (npz.name, meta.name) == ("low_omega_2d.npz", "low_omega_2d.json")
    back = load_dataset_2d(npz, band="low_omega", params_digest=ds.params_digest)
    for name in RUN_ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    for name in ("band", "kind", "excitation", "rate", "gamma", "twin_seeds", "held_out"):
        assert getattr(back, name) == getattr(ds, name)
    assert back.normalisation == ds.normalisation and back.eq5_form == "filtered"
    assert PlantModel2D.from_dict(back.plant) == plant
    info = json.loads(meta.read_text())
    assert list(info)[-2:] == ["npz_sha256", "content_sha256"]
    assert info["reconstruction"]["vector_form"] is True


def test_damaged_or_foreign_files_are_refused(tmp_path):
    npz, meta_path = save_dataset_2d(_small(), tmp_path / "d")
    with pytest.raises(ValueError, match="band"):
        load_dataset_2d(tmp_path / "d", band="high_omega")
    with pytest.raises(ValueError, match="regenerate"):
        load_dataset_2d(tmp_path / "d", params_digest="ffff")
    assert_flipped_bits_are_refused(npz, lambda: load_dataset_2d(tmp_path / "d"), 20)
    text = meta_path.read_text()
    meta_path.write_text(text.replace('"held_out": [\n    2\n  ]', '"held_out": [\n    0\n  ]'))
    assert meta_path.read_text() != text
    with pytest.raises(ValueError, match="content does not match its content_sha256"):
        load_dataset_2d(tmp_path / "d")
    meta_path.write_text(text.replace("srm-lstm-dataset-2d/1", "srm-lstm-dataset/1"))
    with pytest.raises(ValueError, match="expected format"):
        load_dataset_2d(tmp_path / "d")
    meta_path.write_text(text[: len(text) // 2])
    with pytest.raises(ValueError, match="JSON"):
        load_dataset_2d(tmp_path / "d")
    with pytest.raises(FileNotFoundError, match="missing"):
        load_dataset_2d(tmp_path / "nothing")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("kind", "spiral", "field 'kind' is 'spiral'"),
        ("gamma", [0.0075], "field 'gamma' is"),
        ("gamma", [0.0075, -1.0], "field 'gamma' is"),
        ("branch_centre", 1, "field 'branch_centre' is 1"),
        ("held_out", [7], "held_out must name run indices"),
        ("arrays", {"x1": [3, 120, 2]}, "field 'arrays.command' is missing"),
    ],
)
def test_fields_of_the_wrong_type_are_refused(tmp_path, field, value, message):
    _, meta_path = save_dataset_2d(_small(), tmp_path / "d")
    _reseal(meta_path, lambda meta: meta.update({field: value}))
    with pytest.raises(ValueError, match=message) as err:
        load_dataset_2d(tmp_path / "d")
    assert str(meta_path) in str(err.value)


def test_dataset_validates_shapes_and_options():
    ds = _small()
    with pytest.raises(ValueError, match="z_star"):
        Dataset2D(**{**ds.__dict__, "z_star": ds.z_star[:, :-1]})
    with pytest.raises(ValueError, match=r"\(runs >= 1, samples >= 2, 2\)"):
        Dataset2D(**{**ds.__dict__, **{k: getattr(ds, k)[..., 0] for k in RUN_ARRAYS}})
    with pytest.raises(ValueError, match="kind"):
        Dataset2D(**{**ds.__dict__, "kind": "spiral"})
    with pytest.raises(ValueError, match="held_out"):
        Dataset2D(**{**ds.__dict__, "held_out": (0, 1, 2)})


def test_a_bands_excitation_is_excitation_2d_with_its_options():
    from srm.learn.bands import PAPER_BANDS
    from srm.learn.excitation import excitation_2d

    high = PAPER_BANDS["high_omega"]
    got = band_excitation_2d(high, "per_axis", 500, rate=RATE, rng=np.random.default_rng(1))
    want = excitation_2d(
        "per_axis",
        500,
        rate=RATE,
        rng=np.random.default_rng(1),
        signal="sine",
        amplitude=high.amplitude,
        freq_range=high.freq_range,
    )
    np.testing.assert_array_equal(got, want)
    first = np.random.default_rng(1).spawn(1)[0]  # axis a: the band's own planar signal
    np.testing.assert_array_equal(got[:, 0], high.excite(500, rate=RATE, rng=first))
