"""Eq. 5 reconstruction on a synthetic 1-DoF plant with a known z, and the data set files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from srm.learn.dataset import Dataset, load_dataset, save_dataset
from srm.learn.targets import (
    BranchCentre,
    filtered_derivative,
    nrmse,
    reconstruct_hysteresis,
    window_mean,
)
from srm.sysid.inertia import RodInertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap

RATE = 25.0  # Hz


# --- the moving-average derivative -----------------------------------------------------------


def test_filtered_derivative_is_exact_for_quadratics_and_zero_phase():
    t = np.arange(400) / RATE
    x = 0.3 * t**2 - t + 2.0
    d = filtered_derivative(x, rate=RATE)
    np.testing.assert_allclose(d[5:-5], 0.6 * t[5:-5] - 1.0, atol=1e-10)  # centred: no lag
    np.testing.assert_allclose(d, 0.6 * t - 1.0, atol=0.3 / RATE + 1e-12)  # shrunken ends
    # A sine comes out in phase, attenuated by the moving average's sinc gain.
    f = 0.5  # Hz
    s = filtered_derivative(np.sin(2 * np.pi * f * t), rate=RATE)
    gain = np.sin(np.pi * f * 10 / RATE) / (np.pi * f * 10 / RATE)
    np.testing.assert_allclose(
        s[5:-5], gain * 2 * np.pi * f * np.cos(2 * np.pi * f * t[5:-5]), atol=1e-9
    )


def test_filtered_derivative_attenuates_noise():
    rng = np.random.default_rng(0)
    noise = rng.standard_normal(20_000)
    plain = np.gradient(noise) * RATE
    smooth = filtered_derivative(noise, rate=RATE)
    assert np.std(smooth[5:-5]) < 0.25 * np.std(plain)


def test_filtered_derivative_rejects_odd_window():
    with pytest.raises(ValueError, match="window"):
        filtered_derivative(np.zeros(30), rate=RATE, window=9)


# --- eq. 5 on a synthetic plant ----------------------------------------------------------------


def _synthetic_plant() -> PlantModel:
    """A 1-DoF plant slow enough for 25 Hz sampling: M(0) = 0.0625 kg m^2, f_n about 0.9 Hz."""
    return PlantModel(
        inertia=RodInertia(mass_per_length=10.0, length=0.5),
        damping=0.1,
        restorative=RestorativeMap(
            a=(2.0, 0.3, 0.5, 0.0, 0.0), b=(2.0, -0.2, 0.8, 0.0, 0.0), c=0.05
        ),
    )


def _simulate(plant: PlantModel, duration: float = 60.0):
    """Eq. 1 with a rate-independent hysteresis z' = 1.5 x2 - 3 |x2| z (N m), sampled at RATE."""

    def tau(t):
        return 1.0 * np.sin(2 * np.pi * 0.15 * t) + 0.5 * np.sin(2 * np.pi * 0.4 * t + 1.0)

    def f(t, s):
        x1, x2, z = s
        acc = (tau(t) - plant.C(x1, x2) * x2 - plant.D * x2 - plant.R(x1) - z) / plant.M(x1)
        return [x2, float(acc), 1.5 * x2 - 3.0 * abs(x2) * z]

    times = np.arange(round(duration * RATE)) / RATE
    sol = solve_ivp(f, (0.0, times[-1]), [0.0, 0.0, 0.0], t_eval=times, rtol=1e-7, atol=1e-9)
    assert sol.success
    x1, x2, z = sol.y
    return times, x1, x2, z, tau(times)


@pytest.fixture(scope="module")
def synthetic():
    plant = _synthetic_plant()
    return plant, _simulate(plant)


def test_eq5_recovers_known_z(synthetic):
    plant, (_, x1, x2, z, tau) = synthetic
    z_star = reconstruct_hysteresis(x1, x2, tau, plant, rate=RATE)
    inner = slice(250, -5)  # after the start-up ringing (10 s), with the full 10-sample window
    assert nrmse(z_star[inner], z[inner]) < 0.05
    assert np.std(z) > 0.1  # z is a real part of the balance, not a rounding error


def test_eq5_needs_every_term(synthetic):
    """Leaving out the inertial or the damping term spoils the reconstruction (the test bites)."""
    plant, (_, x1, x2, z, tau) = synthetic
    inner = slice(250, -5)
    good = nrmse(reconstruct_hysteresis(x1, x2, tau, plant, rate=RATE)[inner], z[inner])
    no_inertia = PlantModel(
        inertia=RodInertia(mass_per_length=1e-9, length=0.5),
        damping=plant.D,
        restorative=plant.restorative,
    )
    no_damping = PlantModel(inertia=plant.inertia, damping=1e-12, restorative=plant.restorative)
    for wrong in (no_inertia, no_damping):
        bad = nrmse(reconstruct_hysteresis(x1, x2, tau, wrong, rate=RATE)[inner], z[inner])
        assert bad > 3 * good


def test_window_mean_is_the_derivatives_span_mean():
    """filtered_derivative(x) is the span mean of x'; window_mean over the same spans matches it
    (both exact here, the trapezoid rule up to its known error term), so the filtered eq. 5 is one
    filter applied to every term."""
    t = np.arange(300) / RATE
    x = 0.2 * t**3 - t**2 + 3.0 * t
    dx = 0.6 * t**2 - 2.0 * t + 3.0
    inner = slice(5, -5)
    h = 5 / RATE
    # The exact span mean of a quadratic: its value plus its curvature times h^2 / 6.
    exact = dx + 1.2 * h**2 / 6.0
    np.testing.assert_allclose(filtered_derivative(x, rate=RATE)[inner], exact[inner], rtol=1e-9)
    trapezoid = dx + 1.2 * (h**2 / 6.0 + (1 / RATE) ** 2 / 12.0)  # + the rule's own error
    np.testing.assert_allclose(window_mean(dx)[inner], trapezoid[inner], rtol=1e-9)
    np.testing.assert_allclose(window_mean(np.full((2, 40), 3.5)), 3.5)


def test_filtered_eq5_removes_unresolved_ringing():
    """A stiff plant (5 Hz, damping ratio 0.1) under steps through a 20 ms first-order regulator,
    like the twin's: at 25 Hz the printed eq. 5 keeps hat K times the ringing in z*, the
    filtered form recovers the span mean of z."""
    plant = PlantModel(
        inertia=RodInertia(mass_per_length=10.0, length=0.5),
        damping=0.4,
        restorative=RestorativeMap(a=(62.0, 0, 0, 0, 0), b=(62.0, 0, 0, 0, 0), c=0.0),
    )
    lag = 0.02  # s
    times = np.arange(round(30 * RATE)) / RATE
    levels = np.repeat(np.random.default_rng(0).uniform(-1, 1, 10), times.size // 10)

    def f(t, s):
        x1, x2, z, u = s
        command = levels[min(int(t * RATE), times.size - 1)]
        acc = (u - plant.D * x2 - plant.R(x1) - z) / plant.M(x1)
        return [x2, float(acc), 1.5 * x2 - 3.0 * abs(x2) * z, (command - u) / lag]

    sol = solve_ivp(f, (0, times[-1]), [0, 0, 0, 0], t_eval=times, max_step=1e-3, rtol=1e-8)
    x1, x2, z, _ = sol.y
    tau = np.r_[0.0, levels[:-1]]  # the moment commanded over the period that ended at t_k
    printed = reconstruct_hysteresis(x1, x2, tau, plant, rate=RATE, form="paper")
    filtered = reconstruct_hysteresis(x1, x2, tau, plant, rate=RATE, form="filtered")
    ref = window_mean(z)
    assert nrmse(filtered, ref) < 0.3  # measured 0.19
    assert nrmse(printed, ref) > 5.0  # measured 7.2


def test_eq5_rejects_an_unknown_form():
    with pytest.raises(ValueError, match="form must be one of"):
        reconstruct_hysteresis(
            np.zeros(20), np.zeros(20), np.zeros(20), _synthetic_plant(), rate=RATE, form="x"
        )


def test_branch_centre_round_trip_and_checks():
    c = BranchCentre(x1=np.array([-1.0, 0.0, 2.0]), z=np.array([-1e-3, 0.0, 1e-3]))
    back = BranchCentre.from_dict(json.loads(json.dumps(c.to_dict())))
    np.testing.assert_array_equal(back.z, c.z)
    np.testing.assert_allclose(c(np.array([-3.0, -0.5, 1.0, 5.0])), [-1e-3, -5e-4, 5e-4, 1e-3])
    with pytest.raises(ValueError, match="increase strictly"):
        BranchCentre(x1=np.array([0.0, 0.0]), z=np.zeros(2))
    with pytest.raises(ValueError, match="not a branch centre"):
        BranchCentre.from_dict({"x1": [0.0, 1.0]})


def test_eq5_checks_shapes():
    with pytest.raises(ValueError, match="share a shape"):
        reconstruct_hysteresis(
            np.zeros(20), np.zeros(20), np.zeros(19), _synthetic_plant(), rate=RATE
        )


# --- files -----------------------------------------------------------------------------------


def _dataset(band: str = "low_omega", seed: int = 0, runs: int = 3, n: int = 200) -> Dataset:
    rng = np.random.default_rng(seed)
    arr = {k: rng.standard_normal((runs, n)) for k in ("x1", "x2", "z_star", "z_true", "tau_true")}
    arr["z_true_rel"] = arr["z_true"] + 0.1
    command = np.repeat(rng.uniform(-2, 2, (runs, n // 40)), 40, axis=1)
    return Dataset(
        band=band,
        rate=RATE,
        gamma=0.0075,
        command=command,
        tau=0.0075 * command,
        twin_seeds=tuple(range(runs)),
        excitation_seeds=tuple(range(10, 10 + runs)),
        held_out=(runs - 1,),
        plant=_synthetic_plant().to_dict(),
        params_digest="0123456789abcdef",
        eq5_form="filtered",
        eq5_window=8,
        **arr,
    )


def test_round_trip(tmp_path):
    ds = _dataset()
    npz, meta = save_dataset(ds, tmp_path / "low_omega")
    assert npz.name == "low_omega.npz" and meta.name == "low_omega.json"
    back = load_dataset(
        tmp_path / "low_omega.npz", band="low_omega", params_digest="0123456789abcdef"
    )
    for name in ("command", "tau", "x1", "x2", "z_star", "z_true", "z_true_rel", "tau_true"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.held_out == ds.held_out and back.twin_seeds == ds.twin_seeds
    assert back.normalisation == ds.normalisation
    assert (back.eq5_form, back.eq5_window) == ("filtered", 8)
    assert PlantModel.from_dict(back.plant).to_dict() == ds.plant
    info = json.loads(meta.read_text())
    assert info["band"] == "low_omega" and info["rate"] == RATE
    assert info["normalisation"]["response_scale"] == 1e4
    with np.load(npz, allow_pickle=False) as f:  # plain arrays, no pickles
        assert set(f.files) >= {"x1", "x2", "z_star", "t"}


def test_normalisation_uses_training_runs_only():
    ds = _dataset()
    train = ds.features(("x1", "x2", "tau"), ds.train_runs).reshape(-1, 3)
    np.testing.assert_allclose(ds.normalisation["mean"], train.mean(axis=0))
    np.testing.assert_allclose(ds.normalisation["std"], train.std(axis=0))


def test_truncated_file_fails_clearly(tmp_path):
    npz, _ = save_dataset(_dataset(), tmp_path / "d")
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="truncated"):
        load_dataset(tmp_path / "d")


def test_mismatched_files_fail_clearly(tmp_path):
    save_dataset(_dataset(seed=0), tmp_path / "a")
    npz_b, _ = save_dataset(_dataset(seed=1), tmp_path / "b")
    (tmp_path / "a.npz").write_bytes(npz_b.read_bytes())
    with pytest.raises(ValueError, match="do not match"):
        load_dataset(tmp_path / "a")


def test_wrong_band_digest_or_missing_file(tmp_path):
    save_dataset(_dataset(), tmp_path / "d")
    with pytest.raises(ValueError, match="band"):
        load_dataset(tmp_path / "d", band="high_omega")
    with pytest.raises(ValueError, match="regenerate"):
        load_dataset(tmp_path / "d", params_digest="ffffffffffffffff")
    (tmp_path / "d.json").write_text('{"format": "srm-lstm-dataset/1", "band"')
    with pytest.raises(ValueError, match="JSON"):
        load_dataset(tmp_path / "d")
    with pytest.raises(FileNotFoundError, match="missing"):
        load_dataset(tmp_path / "nothing")


def test_dataset_validates_shapes():
    ds = _dataset()
    with pytest.raises(ValueError, match="z_star"):
        Dataset(**{**ds.__dict__, "z_star": ds.z_star[:, :-1]})
    with pytest.raises(ValueError, match="held_out"):
        Dataset(**{**ds.__dict__, "held_out": (0, 1, 2)})


def test_transient_mask_marks_step_redraws_only():
    ds = _dataset("low_omega")
    mask = ds.transient_mask(before=2, after=5)
    jumps = np.flatnonzero(np.diff(ds.command[0]) != 0) + 1
    assert jumps.size > 0
    for k in jumps:
        assert mask[0, k - 2 : k + 5].all()
    assert not mask[0, jumps[0] + 10]
    assert not _dataset("high_omega").transient_mask().any()  # sines are continuous


def test_tau_feature_is_the_applied_moment():
    ds = _dataset()
    tau = ds.features(("tau",))[..., 0]
    np.testing.assert_array_equal(tau[:, 1:], ds.tau[:, :-1])
    assert np.all(tau[:, 0] == 0)


def test_batched_runs_equal_single_twin_runs_bit_for_bit():
    """Data generation steps the runs on one BatchTwin; each run is exactly simulate_run's."""
    from srm.learn.dataset import run_seeds, simulate_run, simulate_runs_batched
    from srm.twin.params import load_params

    params = load_params()
    seeds = run_seeds(3, "low_omega", 2)
    batched = simulate_runs_batched(params, band="low_omega", n_samples=60, seeds=seeds)
    for (ts, es), run in zip(seeds, batched, strict=True):
        ref = simulate_run(params, band="low_omega", n_samples=60, twin_seed=ts, excitation_seed=es)
        for key in ("command", "tau", "x1", "x2", "z_true", "tau_true"):
            np.testing.assert_array_equal(run[key], ref[key], err_msg=key)


# --- integrity: the JSON's content digest, the npz hash and the field checks ------------------


def _reseal(meta_path, edit) -> None:
    """Apply ``edit`` to the metadata and write it with a matching digest (a consistent file,
    made wrongly), so that the field checks, not the digest, are what refuse it."""
    from srm.twin.atomic import atomic_write_json, seal_json

    meta = json.loads(meta_path.read_text())
    edit(meta)
    atomic_write_json(meta_path, seal_json(meta))


def _same_dataset(a: Dataset, b: Dataset) -> bool:
    arrays = ("command", "tau", "x1", "x2", "z_star", "z_true", "z_true_rel", "tau_true")
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in arrays) and all(
        getattr(a, n) == getattr(b, n)
        for n in (
            *("band", "rate", "gamma", "twin_seeds", "excitation_seeds", "held_out", "plant"),
            *("params_digest", "normalisation", "eq5_form", "eq5_window"),
        )
    )


def test_the_dataset_json_carries_a_digest_of_everything_else(tmp_path):
    _, meta_path = save_dataset(_dataset(), tmp_path / "d")
    meta = json.loads(meta_path.read_text())
    assert list(meta)[-2:] == ["npz_sha256", "content_sha256"]
    from srm.twin.atomic import content_digest

    assert meta.pop("content_sha256") == content_digest(meta)


def test_a_changed_digit_in_the_dataset_json_is_refused(tmp_path):
    """Every digit of the metadata changed in turn: refused, or the same data set."""
    _, meta_path = save_dataset(_dataset(), tmp_path / "d")
    text, ref = meta_path.read_text(), load_dataset(tmp_path / "d")
    digits = [i for i, ch in enumerate(text) if ch.isdigit()]
    assert len(digits) > 300
    refused = 0
    for i in digits:
        changed = text[:i] + str((int(text[i]) + 1) % 10) + text[i + 1 :]
        meta_path.write_text(changed)
        try:
            back = load_dataset(tmp_path / "d")
        except ValueError as exc:
            assert str(meta_path) in str(exc), str(exc)
            refused += 1
            continue
        # Accepted only where the new spelling is the same double (a 17th significant digit)
        assert json.loads(changed) == json.loads(text), f"digit {i} changed the content"
        assert _same_dataset(back, ref), f"digit {i} changed the data set"
    assert refused >= 0.95 * len(digits)


def assert_flipped_bits_are_refused(npz, load, n: int) -> None:
    """A bit flipped at each of ``n`` random positions of ``npz`` in turn: ``load()`` refuses
    every one by the npz's hash; the file is restored after."""
    data = npz.read_bytes()
    for pos in np.random.default_rng(0).choice(len(data), n, replace=False):
        damaged = bytearray(data)
        damaged[pos] ^= 1 << (pos % 8)
        npz.write_bytes(damaged)
        with pytest.raises(ValueError, match="contents do not match"):
            load()
    npz.write_bytes(data)


def test_a_flipped_bit_in_the_dataset_npz_is_refused(tmp_path):
    npz, _ = save_dataset(_dataset(), tmp_path / "d")
    assert_flipped_bits_are_refused(npz, lambda: load_dataset(tmp_path / "d"), 200)


def test_an_edited_dataset_json_is_refused(tmp_path):
    _, meta_path = save_dataset(_dataset(), tmp_path / "d")
    meta = json.loads(meta_path.read_text())
    meta["held_out"] = [0]
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="content does not match its content_sha256"):
        load_dataset(tmp_path / "d")
    del meta["content_sha256"]
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="no content_sha256"):
        load_dataset(tmp_path / "d")


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("band", 3, "field 'band' is 3, expected a string"),
        ("band", "Mid-Omega", r"field 'band' is 'Mid-Omega', expected a band name"),
        ("rate", "25", "field 'rate' is '25', expected a finite number"),
        ("rate", 0.0, r"field 'rate' is 0.0, expected a finite number in \(0.0, inf\]"),
        ("gamma", None, "field 'gamma' is None"),
        ("n_runs", 3.0, "field 'n_runs' is 3.0, expected an integer"),
        ("twin_seeds", [0, 1], "field 'twin_seeds' is"),
        ("held_out", ["2"], r"field 'held_out\[0\]' is '2', expected an integer"),
        ("held_out", [7], "held_out must name run indices"),
        ("normalisation", [], "field 'normalisation' is"),
        ("plant", None, "field 'plant' is None"),
        ("reconstruction", None, "field 'reconstruction' is None"),
        ("arrays", {"x1": [3, 200]}, "field 'arrays.command' is missing"),
        ("npz_sha256", "abc", "field 'npz_sha256' is 'abc'"),
        ("params_digest", ..., "field 'params_digest' is missing"),
    ],
)
def test_dataset_json_fields_of_the_wrong_type_are_refused(tmp_path, field, value, message):
    _, meta_path = save_dataset(_dataset(), tmp_path / "d")

    def edit(meta):
        if value is ...:
            del meta[field]
        else:
            meta[field] = value

    _reseal(meta_path, edit)
    with pytest.raises(ValueError, match=message) as err:
        load_dataset(tmp_path / "d")
    assert str(meta_path) in str(err.value) and "srm train" in str(err.value)


def test_dataset_normalisation_and_window_are_checked(tmp_path):
    _, meta_path = save_dataset(_dataset(), tmp_path / "d")
    _reseal(meta_path, lambda m: m["normalisation"].update(std=[1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"field 'normalisation.std\[1\]' is 0.0"):
        load_dataset(tmp_path / "d")
    save_dataset(_dataset(), tmp_path / "d")
    _reseal(meta_path, lambda m: m["reconstruction"].update(moving_average_window="8"))
    with pytest.raises(ValueError, match=r"field 'reconstruction\.moving_average_window' is '8'"):
        load_dataset(tmp_path / "d")


def test_non_finite_dataset_arrays_are_refused(tmp_path):
    from srm.learn.dataset import _sha256

    npz, meta_path = save_dataset(_dataset(), tmp_path / "d")
    with np.load(npz) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["z_star"][0, 3] = np.nan
    np.savez(npz, **arrays)
    _reseal(meta_path, lambda m: m.update(npz_sha256=_sha256(npz)))
    with pytest.raises(ValueError, match="array 'z_star' must hold finite floats"):
        load_dataset(tmp_path / "d")
