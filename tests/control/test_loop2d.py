"""The closed loop about both axes (``run_closed_loop_2d``): two planar plants side by side are
the planar loop per axis bit for bit; on the 2-DoF twin a planar reference lifted onto axis a is
the planar loop on the planar twin; a circle is tracked alike on both axes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from srm.control.baseline import BaselineGains, PerAxisModel2D
from srm.control.controller import make_controller, make_controller_2d
from srm.control.loop import run_closed_loop, run_closed_loop_2d
from srm.control.plants import OneDofPlant, PairPlant2D, TwinPlant, TwinPlant2D, bouc_wen
from srm.control.references import (
    Reference2D,
    Segment,
    circle_reference,
    concatenate,
    lift_reference,
    sine_reference,
    step_reference,
)
from srm.sysid.inertia import nominal_inertia
from srm.sysid.plant import PlantModel
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import load_params
from srm.twin.twin import Twin, Twin2D

# As tests/control/test_closed_loop.py (not imported: it loads torch)
P = load_params()  # models/srm.toml
K = P.bending_stiffness / P.geometry.length  # N m/rad, E I / L of its rod
# N m, the gravity moment of a uniform CC arc clamped horizontally, at x1 = 0: mu g L^2 / 6
G0 = P.mass_per_length * P.mounting.gravity * P.geometry.length**2 / 6


def linear_model(*, offset: float = 0.0) -> PlantModel:
    """The CC rod of models/srm.toml with R = K x1 + offset (beam theory, no twin run)."""
    return PlantModel(
        inertia=nominal_inertia(P),
        damping=P.material.damping,
        restorative=RestorativeMap(a=(K, 0, 0, 0, 0), b=(K, 0, 0, 0, 0), c=offset),
    )


# The planar Bouc-Wen that the isotropic 2-D element is on one axis (n = 2, no b2..b6): with it
# the planar twin and the 2-DoF twin driven with (A, 0) agree to ~1e-15 rad (tests/twin/
# test_twin2d.py). Everything else is the lab's: gravity, chain, noise.
BW2 = {"type": "bouc_wen", "bw_n": 2.0, "bw_beta": [0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]}
PLANAR_LIKE = P.replace(hysteresis=BW2)
# The planar twin's model on a (its plane holds gravity: R(0) = mu g L^2 / 6), none on b
MODEL_2D = PerAxisModel2D(linear_model(offset=G0), linear_model())
REF = concatenate(
    step_reference([0.3, -0.2, 0.0], dwell=2.0),
    sine_reference(0.4, 0.25, duration=4.0, fade_in=0.5),
)  # 10 s, 250 samples: a "step" and a "sine" segment
COLUMNS = ("t", "x1", "x2", "x1_true", "z_true", "z_hat", "tau", "tau_applied", "xi", "s")


def planar_and_2d(params, seed: int):
    """The planar loop on the planar twin and the 2-D loop on the 2-DoF twin along REF lifted
    at plane angle 0, the same seed and gains (k_I = 4)."""
    planar = run_closed_loop(
        TwinPlant(Twin(params, seed=seed)),
        make_controller("baseline", linear_model(offset=G0)),
        REF,
    )
    two = run_closed_loop_2d(
        TwinPlant2D(Twin2D(params, seed=seed)),
        make_controller_2d("baseline", MODEL_2D),
        lift_reference(REF, 0.0),
    )
    return planar, two


def one_dof(seed: int) -> OneDofPlant:
    return OneDofPlant(
        linear_model(),
        hysteresis=bouc_wen(k_z=0.3 * K),
        substeps=10,
        noise=1.7e-3,
        rng=np.random.default_rng(seed),
        tau_limit=0.004,
    )


def test_two_planar_plants_are_the_planar_loop_on_each_axis_bit_for_bit() -> None:
    """PairPlant2D(OneDofPlant, OneDofPlant), a different reference per axis, noise, hysteresis
    and the actuator limit (both clip): every history of each axis is the planar loop's."""
    ref_b = sine_reference(0.3, 0.2, duration=REF.duration, fade_in=0.5)
    ref = Reference2D.from_axes(REF, ref_b)
    gains = BaselineGains(k_I=10.0)
    two = run_closed_loop_2d(
        PairPlant2D(one_dof(7), one_dof(8)),
        make_controller_2d("baseline", PerAxisModel2D(linear_model()), gains=gains),
        ref,
    )
    for i, (seed, r) in enumerate(((7, REF), (8, ref_b))):
        planar = run_closed_loop(
            one_dof(seed), make_controller("baseline", linear_model(), gains=gains), r
        )
        for name in COLUMNS:
            got = getattr(two, name)
            np.testing.assert_array_equal(got if name == "t" else got[:, i], getattr(planar, name))
        assert two.rmse(axis=i) == planar.rmse()
        seg = "step" if i == 0 else None  # the 2-D reference has axis a's segments
        assert two.rmse(seg, axis=i, measured=False) == planar.rmse(seg, measured=False)
        assert two.saturated_fraction_axes[i] == planar.saturated_fraction > 0
    a, b = two.rmse_axes()
    assert two.rmse() == pytest.approx(math.hypot(a, b), rel=1e-14)
    assert two.saturated_fraction >= max(two.saturated_fraction_axes)
    scores = two.scores("sine")
    assert scores["rmse_a"] == two.rmse("sine", axis=0) and set(scores) >= {"rmse", "rmse_b"}


def test_a_lifted_planar_reference_on_the_2d_twin_is_the_planar_loop_without_noise() -> None:
    """Sensor noise off, everything else the lab's: b reads exactly 0, so the law's b moment is
    exactly 0 (R_b(0) = 0, xi_b = 0), the 2-DoF twin gets (A, 0) and is the planar twin on axis a
    to ~1e-15 rad a sample (tests/twin/test_twin2d.py); the loop does not amplify it (reached:
    1.9e-16 rad on x1, the same RMSE to the last digit). Asserted 1e-14 rad."""
    params = PLANAR_LIKE.replace(sensor={"angle_noise": 0.0})
    planar, two = planar_and_2d(params, seed=3)
    assert not planar.diverged and not two.diverged
    assert np.abs(two.x1[:, 0] - planar.x1).max() <= 1e-14
    assert np.abs(two.x1_true[:, 0] - planar.x1_true).max() <= 1e-14
    for seg in (None, "step", "sine"):
        assert abs(two.rmse(seg, axis=0) - planar.rmse(seg)) <= 1e-14
    assert np.all(two.x1[:, 1] == 0.0) and np.all(two.tau[:, 1] == 0.0)
    assert np.all(two.x1_true[:, 1] == 0.0) and two.rmse(axis=1) == 0.0


def test_a_lifted_planar_reference_on_the_2d_twin_is_the_planar_loop_to_the_b_noise() -> None:
    """With the lab's sensor noise the b channel reads its own noise (sigma = 1.7 mrad), so the
    law moves b (true b up to ~2 sigma) and the regulators' per-group dead band, quantisation
    and ballooning act on pressures that now differ: axis a's trajectory departs from the planar
    one by about the noise (reached: RMS 0.8 mrad, max 3.7 mrad; seeds 0, 3, 5: up to 1.2 mrad
    RMS). The RMSEs differ by at most the RMS of that difference (the triangle inequality of the
    RMS norm); asserted: that RMS below 2 sigma and the RMSEs within 1 mrad (reached 0.2 mrad,
    0.12 % of the 0.16 rad RMSE; seeds 0, 3, 5: up to 0.4 mrad)."""
    planar, two = planar_and_2d(PLANAR_LIKE, seed=0)
    sigma = PLANAR_LIKE.sensor.angle_noise
    d = two.x1[:, 0] - planar.x1
    rms_d = float(np.sqrt(np.mean(d**2)))
    assert abs(two.rmse(axis=0) - planar.rmse()) <= rms_d + 1e-15
    assert rms_d <= 2 * sigma
    assert abs(two.rmse(axis=0) - planar.rmse()) <= 1e-3
    assert np.abs(two.x1_true[:, 1]).max() <= 3 * sigma
    assert two.rmse(axis=1) == pytest.approx(sigma, rel=0.2)  # b: its noise and that motion


@pytest.mark.parametrize("frequency", [0.2])
def test_a_circle_is_tracked_alike_on_both_axes(frequency: float) -> None:
    """The lab twin in 3D (the isotropic 2-D element, approximate_2d), the baseline (k_I = 4):
    a 0.4 rad circle, 3 periods. Finite, no clipping; the axes' RMSEs over the periods after the
    first agree within 15 % (reached 0.3 %; isotropy up to gravity, which loads a only), over
    the whole run within 25 % (reached 11 %: the command also jumps to (R, 0) at t = 0, on a)."""
    twin = Twin2D(P, seed=0, approximate_2d=True)
    period = round(P.sensor.rate / frequency)
    ref = circle_reference(0.4, frequency, duration=3 / frequency)
    ref = dataclasses.replace(
        ref, segments=(Segment("first", 0, period), Segment("steady", period, ref.n))
    )
    res = run_closed_loop_2d(
        TwinPlant2D(twin), make_controller_2d("baseline", MODEL_2D, gains=BaselineGains()), ref
    )
    assert not res.diverged and res.saturated_fraction == 0.0
    for seg in ("steady", None):
        a, b = res.rmse_axes(seg)
        assert np.isfinite([a, b]).all() and 0 < a < 0.4 and 0 < b < 0.4
        assert max(a, b) / min(a, b) <= (1.15 if seg == "steady" else 1.25)
    assert res.rmse() == pytest.approx(math.hypot(*res.rmse_axes()), rel=1e-14)


def test_twin_plant_2d_clips_each_axis_to_the_command_limit() -> None:
    twin = Twin2D(P, seed=0, approximate_2d=True)
    plant = TwinPlant2D(twin)
    limit = P.pneumatics.command_limit
    np.testing.assert_array_equal(plant.tau_limit, twin.gamma * limit)
    m = plant.reset()
    assert m.x1.shape == (2,) and m.t == 0.0
    plant.step(np.array([10.0, -10.0]))
    np.testing.assert_allclose(twin.command, [limit, -limit])
    plant.step(np.array([0.5 * plant.tau_limit[0], -0.25 * plant.tau_limit[1]]))
    np.testing.assert_allclose(twin.command, [0.5 * limit, -0.25 * limit], rtol=1e-15)
    x1, z = plant.truth()
    assert x1.shape == z.shape == (2,)
    half = TwinPlant2D(twin, gamma=(2 * twin.gamma[0], twin.gamma[1]), command_limit=1.0)
    g = 0.5 * twin.gamma[1]  # N m: a quarter of a's limit, half of b's
    np.testing.assert_allclose(half.command(np.array([g, g])), [0.25, 0.5], rtol=1e-15)
    with pytest.raises(ValueError, match="2-DoF twin"):
        TwinPlant2D(Twin(P, seed=0))
    with pytest.raises(ValueError, match="gamma must be"):
        TwinPlant2D(twin, gamma=(1.0, -1.0))
    with pytest.raises(ValueError, match="command_limit"):
        TwinPlant2D(twin, command_limit=0.0)


def test_the_loop_stops_and_flags_divergence() -> None:
    plant = PairPlant2D(one_dof(1), one_dof(2))
    ctl = make_controller_2d("baseline", PerAxisModel2D(linear_model()))
    res = run_closed_loop_2d(plant, ctl, lift_reference(REF, 0.5), abort_angle=0.05)
    assert res.diverged and 1 < res.t.size < REF.n
    assert res.x1.shape == (res.t.size, 2)
    assert math.hypot(*res.x1_true[-1]) > 0.05 >= math.hypot(*res.x1_true[-2])
    assert np.isfinite(res.rmse())


def test_loop_errors() -> None:
    plant = PairPlant2D(one_dof(1), one_dof(2))
    ctl = make_controller_2d("baseline", PerAxisModel2D(linear_model()), rate=50.0)
    with pytest.raises(ValueError, match="share one rate"):
        run_closed_loop_2d(plant, ctl, lift_reference(REF))
    with pytest.raises(ValueError, match="one rate"):
        PairPlant2D(one_dof(1), OneDofPlant(linear_model(), rate=50.0))
    a = one_dof(1)
    with pytest.raises(ValueError, match="two plant objects"):
        PairPlant2D(a, a)
    ok = make_controller_2d("baseline", PerAxisModel2D(linear_model()))
    res = run_closed_loop_2d(plant, ok, lift_reference(step_reference([0.1], dwell=1.0)))
    with pytest.raises(ValueError, match="axis"):
        res.rmse(axis=2)
