"""identify_2d: paper II.C about both axes of the 2-DoF twin (``Twin2D``) as a black box, against
the planar identification, the rod's symmetries and the hinge pairs' geometry; the model's API.

The twin runs a quick protocol here: 200 mbar steps (21 set points a branch; eq. 2 needs 6 on each
side of x1 = 0), the default free decay. On the isotropic twin below (gravity off, the ideal
chain, the exactly representable 2-D element) a quarter turn of the rod about its axis maps the a
hinges onto the b hinges exactly (tests/twin/test_twin2d.py), so what differs between the axes is
the sensor noise and what the identification makes of it.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from srm.sysid.inertia import nominal_inertia
from srm.sysid.plant import identify
from srm.sysid.plant2d import (
    AxisView,
    PlantModel2D,
    RodInertia2D,
    identify_2d,
    identify_axis,
    run_staircase_2d,
)
from srm.sysid.staircase import SweepConfig, static_sweep
from srm.sysid.static_map import RestorativeMap
from srm.twin.params import load_params
from srm.twin.twin import Twin, Twin2D

# The planar Bouc-Wen that the isotropic bouc_wen_2d is on one axis (n = 2, no b2..b6): the 2-DoF
# twin takes it without approximate_2d, and along a it is the planar twin's element.
BW2 = {"type": "bouc_wen", "bw_n": 2.0, "bw_beta": [0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]}
# Gravity off, the ideal chain (quantisation, dead band and ballooning act per chamber group and
# would turn the moment off the command), the isotropic element; the lab's sensor noise, springs
# (quadratic and cubic) and hysteresis: every anisotropy off but the hinge pairs' own.
ISO = load_params(profile="ideal").replace(hysteresis=BW2, mounting={"gravity": 0.0})
# The lab rod with gravity and every imperfection of its chain, the element exactly representable.
LAB_BW2 = load_params().replace(hysteresis=BW2)
STEP = SweepConfig(step=0.2)
N = ISO.simulation.n_links


@pytest.fixture(scope="module")
def iso():
    return identify_2d(ISO, sweep=STEP, approximate_2d=False)


# --- (a) axis a is the planar identification ----------------------------------------------------
def test_axis_a_is_the_planar_identification(iso):
    """With A_b = 0 the 2-DoF twin is the planar twin to rounding (x1 within 1e-14 rad a sample,
    reached 9e-16, with the same noise draws: tests/twin/test_twin2d.py), and axis a's
    experiments are the planar identify's (the same protocols, seeds and set points). So every
    discrete choice (each hold's length, the knocks, the envelope's window) is the planar one and
    every number the planar one to that rounding, carried through fits that are linear in the
    data: x1 within 1e-14 rad (a settled mean of such readings; reached 4e-16), hat R within 1e-12
    of its moment range (eq. 2's least squares, condition number 5e3 after column scaling;
    reached 3e-16) and sigma, hat D within 1e-10 relative (a log-envelope fit whose floor is the
    1.7e-3 rad noise, 1e-14 / 1.7e-3 ~ 1e-11; reached 9e-16).
    """
    planar = identify(ISO, seed=0, sweep=STEP)
    a = iso.axes[0]
    got, want = a.staircase.sweep, planar.sweep
    for name in ("hold_ascending", "hold_descending", "command", "tau"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    assert (got.rest_samples, got.lead_in_samples) == (want.rest_samples, want.lead_in_samples)
    assert np.abs(got.x1_ascending - want.x1_ascending).max() <= 1e-14
    assert np.abs(got.x1_descending - want.x1_descending).max() <= 1e-14
    assert got.noise == pytest.approx(want.noise, rel=1e-12)
    x = np.linspace(*want.x1_ascending[[0, -1]], 101)
    span = np.ptp(want.tau)
    assert np.abs(a.restorative.map(x) - planar.restorative.map(x)).max() <= 1e-12 * span
    dec, ref = a.damping, planar.damping
    assert dec.t.size == ref.t.size and dec.excitation.attempts == ref.excitation.attempts
    assert dec.fit.window == pytest.approx(ref.fit.window, abs=1e-12)
    assert dec.fit.sigma == pytest.approx(ref.fit.sigma, rel=1e-10)
    assert dec.damping == pytest.approx(ref.damping, rel=1e-10)
    assert iso.plant.damping[0] == dec.damping and iso.plant.gamma[0] == planar.sweep.tau[-1] / 2.0
    # hat M along a is the planar hat M: M(theta) along the bending plane
    for th in (-1.2, 0.0, 0.7):
        assert iso.plant.M((th, 0.0))[0, 0] == pytest.approx(float(planar.plant.M(th)), rel=1e-12)


def test_on_the_lab_chain_with_gravity_the_axis_a_staircase_is_the_planar_one():
    """The lab's chain (quantisation, dead band, ballooning, delay, asymmetric lag, latency) and
    gravity, a coarse staircase: the same holds, x1 within 1e-14 rad; theta_b reads noise alone
    (the b hinges carry exactly no moment, test_twin2d), within 6 sigma of a 10-sample mean."""
    cfg = SweepConfig(step=0.5, command_min=-1.5, command_max=1.5)
    planar = static_sweep(Twin(LAB_BW2, seed=3), sample_rate=LAB_BW2.sensor.rate, config=cfg)
    run = run_staircase_2d(
        Twin2D(LAB_BW2, seed=3), "a", sample_rate=LAB_BW2.sensor.rate, config=cfg
    )
    assert np.array_equal(run.sweep.hold_ascending, planar.hold_ascending)
    assert np.array_equal(run.sweep.hold_descending, planar.hold_descending)
    assert np.abs(run.sweep.x1_ascending - planar.x1_ascending).max() <= 1e-14
    assert np.abs(run.sweep.x1_descending - planar.x1_descending).max() <= 1e-14
    assert np.ptp(planar.x1_mean) > 1.0  # a wide loop, the sag included
    sigma = LAB_BW2.sensor.angle_noise / math.sqrt(cfg.settle_samples)
    off = np.r_[run.x1_ascending[:, 1], run.x1_descending[:, 1]]
    assert np.abs(off - LAB_BW2.sensor.angle_bias).max() <= 6 * sigma


# --- (b) isotropy --------------------------------------------------------------------------------
def test_without_gravity_the_two_axes_maps_agree(iso):
    """The b staircase is the a staircase turned by a right angle (to rounding), read through an
    independent noise stream. Each settled point is within the settling tolerance (the spread a
    settled window may hold, 5 x the noise std) of where the rod comes to rest, so the axes'
    branch means agree within that tolerance (reached 1.9e-3 rad of 8.6e-3), their branch gaps
    within two (reached 4.0e-3 rad), and the two maps within the moment the tolerance is worth at
    the stiffest point of the range, K_max x tolerance (reached 0.17 of it). The free decays are
    the same physics: their decay rates and frequencies agree to the envelope fit's accuracy, 3%
    (tests/sysid/test_identification.py; reached 0.3%), and so does hat D / hat K = 2 sigma /
    omega_n^2 (reached 0.2%); hat D also carries the slope of the eq. 2 fit at rest, which 21
    noisy points pin to a few percent (reached 2%, allowed 10%).
    """
    a, b = iso.axes
    tol = max(a.staircase.sweep.tolerance, b.staircase.sweep.tolerance)
    assert np.abs(a.staircase.sweep.x1_mean - b.staircase.sweep.x1_mean).max() <= tol
    assert np.abs(a.staircase.sweep.branch_gap - b.staircase.sweep.branch_gap).max() <= 2 * tol
    lo = max(a.restorative.x1_range[0], b.restorative.x1_range[0])
    hi = min(a.restorative.x1_range[1], b.restorative.x1_range[1])
    x = np.linspace(lo, hi, 201)
    k_max = max(max(abs(f.restorative.map.slope(v)) for v in x) for f in (a, b))
    assert np.abs(a.restorative.map(x) - b.restorative.map(x)).max() <= k_max * tol
    assert a.damping.fit.sigma == pytest.approx(b.damping.fit.sigma, rel=0.03)
    assert a.damping.fit.frequency == pytest.approx(b.damping.fit.frequency, rel=0.03)
    ratio = [f.damping.damping / f.damping.stiffness for f in (a, b)]
    assert ratio[0] == pytest.approx(ratio[1], rel=0.03)
    assert iso.plant.damping[0] == pytest.approx(iso.plant.damping[1], rel=0.1)
    assert iso.plant.gamma[0] == iso.plant.gamma[1]
    # The twin's own model is isotropic too (the truth, for scoring): D = d I.
    assert iso.truth.D[0, 0] == iso.truth.D[1, 1] and iso.truth.D[0, 1] == 0.0


# --- (c) the coupling ----------------------------------------------------------------------------
def test_the_coupling_is_small_and_the_hinge_pairs_universal_joint(iso):
    """About an axis the other axis' hinges carry exactly no moment (the planar actuation meets
    b coefficients of opposite sign; a b command's groups p_0 = p_1 / 2 cancel on a) and, gravity
    off, nothing loads them: the reading across the run is the sensor noise of a settled mean,
    RMS within 3 and max within 6 x that (``Coupling2D.resolution``; reached 1.6 and 3.3).

    Along the diagonal (psi = 45 degrees) the hinge pairs act like a universal joint: the tip's
    rotation vector tilts off the bending plane's normal by theta sin 2 psi / (4 N), and the
    sensor reads the swing turned by half the twist, across the run by (theta_a theta_b / (4 N))
    (u . x1) = theta^3 / (8 N) (srm.twin.sensors.tip_angles_from_frame): 0.03 rad at theta = 1.7
    rad, N = 20. Less that term, at most half of the across part is left (reached 0.24). The
    rest of the diagonal's departure from the per-axis maps is the isotropic element's, which
    couples the axes through |z|. All of it is well below the hysteresis the per-axis eq. 2
    misses anyway (``Coupling2D.significant`` is False; reached 0.13 of it, allowed 0.2,
    significant above 0.32).
    """
    c = iso.coupling
    for rms, peak in ((c.cross_a_rms, c.cross_a_max), (c.cross_b_rms, c.cross_b_max)):
        assert rms <= 3 * c.resolution and peak <= 6 * c.resolution
    d = iso.diagonal
    # the diagonal's moments per axis, gamma A / sqrt 2, lie within the axis runs' range
    assert np.all(np.isfinite(c.prediction))
    u = np.asarray(d.direction)
    x = d.x1_mean
    diff = x - c.prediction
    across = diff @ np.array([-u[1], u[0]])
    twist = x[:, 0] * x[:, 1] / (4 * N) * (x @ u)
    theta = np.linalg.norm(x, axis=1)
    assert np.allclose(twist, np.sign(x @ u) * theta**3 / (8 * N), rtol=0.02, atol=1e-4)
    assert np.sqrt(np.mean((across - twist) ** 2)) <= 0.5 * np.sqrt(np.mean(across**2))
    assert c.diagonal_across_rms == pytest.approx(np.sqrt(np.mean(across**2)))
    assert not c.significant and c.largest == c.diagonal_rms
    assert c.diagonal_rms <= 0.2 * c.hysteresis


# --- the inertia ---------------------------------------------------------------------------------
def test_cc_inertia_in_the_bending_plane_is_the_twins():
    """hat M(x1) (2, 2), the CC rod turned into the bending plane, against the twin's own projected
    inertia J^T M(J x1) J: along the plane the planar CC hat M, across it the turn of the plane;
    isotropic at straight. The twin is a chain of N hinge pairs, not a continuum (the planar test
    allows 10%); reached 0.07% along the plane, 3% across it, 1.5% on the diagonal."""
    rod = nominal_inertia(ISO)
    model = RodInertia2D(rod)
    red = Twin2D(ISO).reduction
    assert np.array_equal(model.M((0.0, 0.0)), float(rod.M(0.0)) * np.eye(2))
    for th in (0.5, 1.0, 1.5):
        for x1 in ((th, 0.0), (0.0, -th), (th / math.sqrt(2), th / math.sqrt(2))):
            got, want = model.M(x1), red.M(np.array(x1))
            assert np.allclose(got, want, rtol=0.0, atol=0.05 * want[0, 0]), (x1, got, want)
        # along a the planar CC inertia; across, the plane's turn, which is softer
        assert model.M((th, 0.0))[0, 0] == pytest.approx(float(rod.M(th)), rel=1e-12)
        assert model.M((0.0, th))[0, 0] < model.M((0.0, th))[1, 1]
    stacked = model.M(np.array([[0.3, -0.2], [0.0, 0.0]]))
    assert stacked.shape == (2, 2, 2) and np.allclose(stacked[0], stacked[0].T)


# --- (d) the model's round trip ----------------------------------------------------------------
def test_the_plant_model_round_trips_through_json(iso):
    plant = iso.plant
    back = PlantModel2D.from_dict(json.loads(json.dumps(plant.to_dict())))
    assert back == plant
    x = np.array([[0.3, -0.7], [-1.1, 0.2], [0.0, 0.0]])
    assert np.array_equal(back.R(x), plant.R(x)) and np.array_equal(back.M(x), plant.M(x))
    assert np.array_equal(back.D, plant.D) and np.array_equal(back.D, np.diag(plant.damping))
    assert plant.R(x).shape == (3, 2) and plant.R((0.3, -0.7)).shape == (2,)
    assert plant.R((0.3, -0.7))[1] == plant.restorative[1](-0.7)
    # the whole record is JSON, the truth beside the estimates
    data = json.loads(json.dumps(iso.to_dict(), allow_nan=False))
    assert set(data["errors"]) == {"a", "b"} and data["coupling"]["significant"] is False


# --- (e) bad input -------------------------------------------------------------------------------
def _plant() -> PlantModel2D:
    k = (0.0087, 0.001, 0.0, 0.0, 0.0)
    return PlantModel2D(
        inertia=RodInertia2D(nominal_inertia(ISO)),
        damping=(5e-5, 5.1e-5),
        gamma=(0.0075, 0.0075),
        restorative=(RestorativeMap(a=k, b=k, c=0.003), RestorativeMap(a=k, b=k, c=0.0)),
    )


BAD_PLANTS = {
    "damping": (
        lambda d: d["damping"].__setitem__(1, -1e-5),
        r"plant2d.damping\[b\] \(hat D_b\) = -1e-05 is out of range: allowed a finite number in "
        r"\(0, inf\) N m s/rad",
    ),
    "gamma": (
        lambda d: d["gamma"].__setitem__(0, float("nan")),
        r"plant2d.gamma\[a\] = nan .*\(0, inf\) N m/bar",
    ),
    "damping-count": (
        lambda d: d.__setitem__("damping", [1e-5]),
        r"plant2d.damping = \[1e-05\] .* two values",
    ),
    "coefficient": (
        lambda d: d["restorative"][0]["b"].__setitem__(2, float("inf")),
        r"plant2d.restorative\[a\]: .*coefficient b\[2\] \(b3\) = inf",
    ),
    "order": (lambda d: d["restorative"][1]["a"].pop(), r"plant2d.restorative\[b\]: expected 5"),
    "length": (lambda d: d["inertia"].__setitem__("length", 0.0), r"plant2d.inertia: .*length"),
    "missing": (lambda d: d.pop("gamma"), r"missing entries \['gamma'\]"),
}


@pytest.mark.parametrize("case", list(BAD_PLANTS))
def test_a_bad_plant_model_is_refused_by_name(case):
    edit, match = BAD_PLANTS[case]
    data = json.loads(json.dumps(_plant().to_dict()))
    edit(data)
    with pytest.raises(ValueError, match=match):
        PlantModel2D.from_dict(data)


def test_bad_arguments_are_refused_by_name():
    with pytest.raises(ValueError, match=r"params = .* expected SRMParams"):
        identify_2d({"geometry": {}})
    with pytest.raises(ValueError, match=r"seed = -1 .* integer >= 0"):
        identify_2d(ISO, seed=-1)
    with pytest.raises(ValueError, match=r"damping_method = 'mass' .* \('stiffness', 'inertia'\)"):
        identify_2d(ISO, damping_method="mass")
    with pytest.raises(ValueError, match="quick = True and a sweep"):
        identify_2d(ISO, quick=True, sweep=STEP)
    with pytest.raises(ValueError, match=r"sweep = 0.2 .* SweepConfig"):
        identify_2d(ISO, sweep=0.2)
    with pytest.raises(ValueError, match=r"axis = 'c' .* \('a', 'b'\)"):
        identify_axis(ISO, "c")
    with pytest.raises(ValueError, match=r"run = 'd' .* \('a', 'b', 'diagonal'\)"):
        run_staircase_2d(None, "d", sample_rate=25.0, config=STEP)
    with pytest.raises(ValueError, match=r"direction = \(1, 1\) .* unit 2-vector"):
        AxisView(Twin2D(ISO), (1, 1))
    with pytest.raises(ValueError, match=r"x1: shape \(3,\) .* \(2,\) or \(\.\.\., 2\)"):
        _plant().R(np.zeros(3))
    with pytest.raises(ValueError, match=r"PlantModel2D.damping\[a\] \(hat D_a\) = 0 "):
        PlantModel2D(**{**_plant().__dict__, "damping": (0, 1e-5)})
