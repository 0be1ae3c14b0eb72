"""The 2-DoF twin (``Twin2D``, dof = 2) through the lab's signal chain: against the planar twin,
against the rod's symmetries, and its API (save/restore, seeds, bad commands, divergence).

The command (A_a, A_b) (bar) is allocated onto the three chamber groups as the least pressures
whose moment is gamma (A_a, A_b) (``srm.twin.chain.command_to_pressures_2d``); each group then
passes the planar twin's regulators, transport delay and lag, and the EM sensor reads the tip
frame's (theta_a, theta_b) with the planar sensor's latency, bias, noise and derivative per axis.
"""

from __future__ import annotations

import math
from functools import cache

import mujoco
import numpy as np
import pytest
from srm.experiments import facts
from srm.twin import hysteresis
from srm.twin.chain import command_to_pressures_2d
from srm.twin.mjcf import DEFAULT_XML_PATH, build_xml
from srm.twin.params import load_params
from srm.twin.pneumatics import command_to_pressures
from srm.twin.reduction import Readout2D
from srm.twin.twin import SimulationDiverged, Twin, Twin2D

IDEAL = load_params(profile="ideal")
LAB = load_params()
# The planar Bouc-Wen that the isotropic bouc_wen_2d is on one axis (n = 2, no b2..b6).
BW2 = {"type": "bouc_wen", "bw_n": 2.0, "bw_beta": [0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]}
# Every imperfection of the chain on, as tests/twin/test_lab_chain.py: the delay spans more than
# a period, the latency two and a half.
ALL_ON = {
    "pneumatics": {
        "fill_time_constant": 0.015,
        "exhaust_time_constant": 0.045,
        "regulator_dead_time": 0.012,
        "tubing_length": 20.0,
        "pressure_resolution": 0.01,
        "dead_band": 0.03,
        "ballooning": 0.08,
    },
    "sensor": {"latency": 0.1, "angle_bias": 0.004},
    "mounting": {"tip_payload": 0.002},
}
# The lab rod (gravity, polynomial springs, Prony branches, sensor noise) with the exactly
# representable element and every chain imperfection on.
CHAIN = LAB.replace(hysteresis=BW2, **ALL_ON)
N = LAB.simulation.n_links


def rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


# --- (a) the planar special case --------------------------------------------------------------
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_with_a_b_command_of_zero_the_twin_is_the_planar_twin(native, request):
    """The same commands (3 s, some beyond the regulators' 3 bar) on the planar twin and, as
    (A, 0), on the 2-DoF twin, every chain imperfection on, gravity on, the same seed:

    - the allocation reduces exactly to the planar one, so the set points (quantised, dead band,
      ballooning, delayed) and the lagged pressures are the planar twin's bit for bit;
    - b stays at exactly 0 (hinges, x1, x2, z, tau): the planar actuation p_1 = p_2 meets b
      coefficients of exactly opposite sign, and gravity (-z) has no b component at q_b = 0;
    - theta_a tracks the planar tip angle to rounding, measured and true: the element along one
      axis is the planar one (n = 2) and the sensor's in-plane reading is the planar one exactly,
      and the a channel draws the planar twin's noise. Not bit for bit: the discrete integrator
      factors the 2N-dof M + h D + h^2 K (zero a-b couplings interleaved) and the 2-D element
      rounds in another order (test_twin3d's locked-axis test: 7e-17 rad per hinge). Reached
      (both paths): 9e-16 rad on x1 measured and 1e-15 true, 2e-14 rad/s on x2 (the derivative
      divides by the 40 ms period), 5e-18 N m on z, tau equal; asserted 1e-14 rad (x1, about 20
      ulps of 1 rad), 1e-12 rad/s and 1e-15 N m (z, tau).
    """
    if native:
        request.getfixturevalue("native")
    planar, twin = Twin(CHAIN, seed=5, native=native), Twin2D(CHAIN, seed=5, native=native)
    commands = np.random.default_rng(0).uniform(-3.5, 3.5, 75)
    dx1, dx2, dt, x1, sat = [], [], [], [], []
    for a in commands:
        m1, m2 = planar.step(a), twin.step((a, 0.0))
        t1, t2 = planar.truth(), twin.truth()
        assert np.array_equal(t2.command_pressures, t1.command_pressures)
        assert np.array_equal(t2.pressures, t1.pressures) and t2.saturated == t1.saturated
        assert t2.x1[1] == t2.x2[1] == t2.z_true[1] == t2.tau[1] == 0.0
        assert np.all(t2.qpos[1::2] == 0.0)
        dx1.append(abs(m2.x1[0] - m1.x1))
        dx2.append(abs(m2.x2[0] - m1.x2))
        dt.append([abs(t2.x1[0] - t1.x1), abs(t2.z_true[0] - t1.z_true), abs(t2.tau[0] - t1.tau)])
        x1.append(t1.x1)
        sat.append(t1.saturated)
        # b reads the bias and the b channel's noise alone (0.0017 rad RMS)
        assert abs(m2.x1[1] - CHAIN.sensor.angle_bias) < 6 * CHAIN.sensor.angle_noise
    assert np.ptp(x1) > 1.0 and any(sat)  # a wide sweep, saturation included
    assert max(dx1) <= 1e-14 and max(dx2) <= 1e-12
    assert np.max(np.array(dt)[:, 0]) <= 1e-14 and np.max(np.array(dt)[:, 1:]) <= 1e-15


def test_without_noise_b_reads_exactly_the_bias():
    """By the same symmetry the b channel reads the tip at exactly 0: the bias, rate 0."""
    params = CHAIN.replace(sensor={"angle_noise": 0.0})
    twin = Twin2D(params, seed=0)
    for a in np.random.default_rng(1).uniform(-2.5, 2.5, 30):
        m = twin.step((a, 0.0))
        assert m.x1[1] == params.sensor.angle_bias and m.x2[1] == 0.0


# --- (b) isotropy ------------------------------------------------------------------------------
# Gravity off, linear springs, the isotropic element, the ideal chain (one lag for fill and
# exhaust, no quantisation, dead band or ballooning: each acts per group, so each would turn the
# moment off the command), no noise: every anisotropy of the twin off but the hinge pairs' own.
ISOTROPIC = facts.linear_params(IDEAL, hysteresis=BW2)
SWEEP = 1.0 * np.sin(2 * np.pi * 0.25 * np.arange(1, 101) / 25)  # bar: one 4 s loop


@cache
def sweep(phi_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The measured x1, true x1 and z (each (100, 2)) of the sweep along (cos phi, sin phi)."""
    twin = Twin2D(ISOTROPIC, seed=0)
    e = np.array([math.cos(math.radians(phi_deg)), math.sin(math.radians(phi_deg))])
    m, x, z = [], [], []
    for a in SWEEP:
        m.append(twin.step(a * e).x1)
        truth = twin.truth()
        x.append(truth.x1)
        z.append(truth.z_true)
    return np.array(m), np.array(x), np.array(z)


def universal_joint_reading(x1: np.ndarray) -> np.ndarray:
    """The sensor's reading of a CC shape with joint sums x1, to O(theta^5 / N): the hinge
    pairs' twist turns it by tau / 2, tau = theta_a theta_b / (2 N) (``tip_angles_from_frame``)."""
    ta, tb = x1[..., 0], x1[..., 1]
    tau = ta * tb / (2 * N)
    turn = (tau / 2)[..., None] * np.stack([-tb, ta], -1)
    return x1 + turn - (ta * tb / (12 * N**2))[..., None] * np.stack([tb, ta], -1)


@pytest.mark.parametrize("phi", [90.0, 180.0, 270.0])
def test_a_command_turned_by_a_right_angle_turns_the_tip_exactly(phi):
    """Gravity off, a quarter turn of the rod about its axis maps the a hinges onto the b hinges
    and the rotated command onto the rotated moment (the allocation's pressures in fixed
    ratios, the lag linear): the tip angles turn by phi to rounding, measured and true, through a
    whole hysteresis loop (reached 6e-16 rad; asserted 1e-14)."""
    m0, x0, z0 = sweep(0.0)
    m, x, z = sweep(phi)
    r = rot(math.radians(phi))
    assert np.abs(m - m0 @ r.T).max() <= 1e-14 and np.abs(x - x0 @ r.T).max() <= 1e-14
    assert np.abs(z - z0 @ r.T).max() <= 1e-12 * np.abs(z0).max()
    assert np.abs(x0[:, 0]).max() > 0.7 and np.all(x0[:, 1] == 0.0)


@pytest.mark.parametrize("phi", [30.0, 45.0, 200.0])
def test_a_command_turned_by_any_angle_turns_the_tip_but_for_the_hinge_pairs(phi):
    """Gravity off, the sweep (theta up to 0.77 rad) along (cos phi, sin phi):

    - true tip angles (joint sums): in joint space the tendons' moments, the linear springs, the
      isotropic element and the damping are all isotropic, so are the statics; only the
      inertia is not: a hinge pair is a universal joint, whose mass matrix at 45 degrees differs
      from the turned planar one by ~0.8% at 0.77 rad. The error is that share of the inertial
      moment, ~ 0.008 theta'' / omega_1^2 = 0.008 x 1.9 / 925 = 1.6e-5 rad (reached 2e-5);
      asserted 1e-4 rad, and z within the element's CC stiffness times that (reached 8e-8 N m);
    - the reading: the pairs' twist turns the swing by tau / 2 (the sensor's closed form,
      universal_joint_reading, up to 3e-3 rad here), which the reading of the turned planar
      run, so corrected, meets to the expansion's remainder 0.03 theta^5 / N (4e-4 rad) plus the
      true angles' bound (reached 1.6e-4); the correction explains over 90% of the difference.
    """
    m0, x0, z0 = sweep(0.0)
    m, x, z = sweep(phi)
    r = rot(math.radians(phi))
    bound = 1e-4
    assert np.linalg.norm(x - x0 @ r.T, axis=1).max() <= bound
    k_cc = hysteresis.small_strain_stiffness(ISOTROPIC) / N  # N m/rad, the element in CC mode
    assert np.linalg.norm(z - z0 @ r.T, axis=1).max() <= k_cc * bound
    turned = m0 @ r.T
    theta = np.linalg.norm(turned, axis=1)
    residual = np.linalg.norm(m - universal_joint_reading(turned), axis=1)
    assert np.all(residual <= 0.03 * theta**5 / N + bound)
    assert np.linalg.norm(m - turned, axis=1).max() > 10 * residual.max()


# --- (c) save / restore, (d) seeds -------------------------------------------------------------
@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_get_state_set_state_continues_bit_for_bit(native, request):
    """Mid-run, with commands in flight (the delay) and readings pending (the latency)."""
    if native:
        request.getfixturevalue("native")
    twin = Twin2D(CHAIN, seed=7, native=native)
    rng = np.random.default_rng(5)
    for a in rng.uniform(-2.0, 2.0, (12, 2)):
        twin.step(a)
    saved = twin.get_state()
    assert twin.chain.commands and len(twin.chain.readings) > 1
    tail = rng.uniform(-2.5, 2.5, (25, 2))
    first = [twin.step(a) for a in tail]
    truth = twin.truth()
    other = Twin2D(CHAIN, seed=99, native=native)
    other.step((1.7, -0.4))  # some unrelated history, then restore
    other.set_state(saved)
    second = [other.step(a) for a in tail]
    assert first == second  # Measurement2D compares bit for bit
    again = other.truth()
    assert np.array_equal(truth.qpos, again.qpos) and np.array_equal(truth.z_true, again.z_true)
    assert np.array_equal(twin.command, other.command)


def test_seeded_runs_are_bit_reproducible_and_the_noise_streams_independent():
    commands = np.random.default_rng(3).uniform(-2.0, 2.0, (40, 2))

    def run(seed: int, params=CHAIN) -> np.ndarray:
        twin = Twin2D(params, seed=seed)
        return np.array([np.concatenate([m.x1, m.x2]) for m in map(twin.step, commands)])

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert np.all(a[:, :2] != c[:, :2])  # every reading on both axes differs with the seed
    twin = Twin2D(CHAIN, seed=7)
    first = [twin.step(u) for u in commands]
    twin.reset()
    assert [twin.step(u) for u in commands] == first
    # The noise does not touch the physics: less the noise-free run it is the noise itself.
    noise = a[:, :2] - run(7, CHAIN.replace(sensor={"angle_noise": 0.0}))[:, :2]
    sigma = CHAIN.sensor.angle_noise
    assert np.all(np.abs(noise.std(axis=0) / sigma - 1.0) < 0.3)
    assert abs(np.corrcoef(noise.T)[0, 1]) < 0.5  # two streams, not one seed twice
    # axis a draws the planar twin's stream, axis b the seed's first child
    assert noise[0, 0] == pytest.approx(sigma * np.random.default_rng(7).standard_normal(2)[1])
    child = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(0,)))
    assert noise[0, 1] == pytest.approx(sigma * child.standard_normal(2)[1])


# --- (e) bad commands, models, divergence ------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "error", "match"),
    [
        (1.5, ValueError, r"command = 1\.5: shape \(\), expected \(2,\): \(A_a, A_b\)"),
        ([1.0], ValueError, r"command = \[1\.0\]: shape \(1,\), expected \(2,\)"),
        ([1.0, 0.0, 0.5], ValueError, r"shape \(3,\), expected \(2,\): \(A_a, A_b\), the pressure"),
        (np.zeros((2, 1)), ValueError, r"shape \(2, 1\), expected \(2,\)"),
        ([[1.0], [2.0, 3.0]], ValueError, r"command = \[\[1\.0\], \[2\.0, 3\.0\]\]: not an array"),
        ([float("nan"), 0.0], ValueError, r"command = \[nan, 0\.0\]: expected finite"),
        ((0.0, float("inf")), ValueError, r"expected finite"),
        ("12", TypeError, r"command = '12': expected \(A_a, A_b\).*not a string"),
        ([True, False], TypeError, r"dtype bool, expected real numbers"),
        ([1j, 0.0], TypeError, r"dtype complex128, expected real numbers"),
    ],
)
def test_a_bad_command_names_the_field_its_value_and_what_is_allowed(command, error, match):
    twin = Twin2D(CHAIN, seed=0)
    twin.step((0.5, 0.5))
    before = twin.get_state()
    with pytest.raises(error, match=match):
        twin.step(command)
    after = twin.get_state()  # refused before anything moved
    assert after["sample_index"] == before["sample_index"] == 1
    assert np.array_equal(after["physics"], before["physics"])


def test_models_of_the_wrong_kind_are_refused():
    with pytest.raises(ValueError, match=r"bends in one plane .* Readout2D needs the hinge pairs"):
        Twin2D(LAB, xml=DEFAULT_XML_PATH.read_text())
    with pytest.raises(ValueError, match="read it with Readout2D"):
        Twin(LAB, xml=build_xml(CHAIN, dof=2))
    # the lab's planar element (n = 1, asymmetry) is no 2-D element unless asked for
    with pytest.raises(ValueError, match=r"hysteresis.bw_n = 1.0 .*approximate_2d=True"):
        Twin2D(LAB)
    twin = Twin2D(LAB, approximate_2d=True)
    assert twin.element is not None and twin.element.type_name == "bouc_wen_2d+prony:2"
    assert np.all(np.isfinite(twin.step((1.0, -1.0)).x1))
    # the XML alone is the model
    xml = build_xml(CHAIN, dof=2)
    a, b = Twin2D(CHAIN, seed=4, xml=xml), Twin2D(CHAIN, seed=4)
    assert [a.step((1.0, 0.5)) for _ in range(5)] == [b.step((1.0, 0.5)) for _ in range(5)]


@pytest.mark.parametrize("native", [False, True], ids=["python", "native"])
def test_divergence_raises_with_time_and_last_good_state(native, tmp_path, monkeypatch, request):
    if native:
        request.getfixturevalue("native")
    monkeypatch.chdir(tmp_path)  # MuJoCo logs the warning to ./MUJOCO_LOG.TXT
    twin = Twin2D(CHAIN, seed=0, native=native)
    for _ in range(5):
        twin.step((1.0, 1.0))
    good = twin.get_state()
    twin.data.qvel[1] = float("nan")  # a b hinge blown up
    with pytest.raises(SimulationDiverged, match=r"diverged between t = .* restored") as info:
        twin.step((1.0, 1.0))
    assert info.value.time > good["time"] and "mjWARN_BADQVEL" in str(info.value)
    restored = twin.get_state()["physics"]
    assert np.array_equal(info.value.last_good_state["physics"], restored, equal_nan=True)


# --- the allocation and the readout ------------------------------------------------------------
PMAX = LAB.pneumatics.pressure_max


@cache
def projections() -> np.ndarray:
    return Twin2D(CHAIN).readout.projections


@pytest.mark.parametrize("a", [-4.0, -3.0, -1.3, -0.0, 0.0, 0.7, 3.0, 3.2])
def test_the_allocation_of_a_command_along_a_is_the_planar_one_exactly(a):
    got = command_to_pressures_2d((a, 0.0), pressure_max=PMAX, projections=projections())
    want = command_to_pressures(a, pressure_max=PMAX)
    assert np.array_equal(got[0], want[0]) and got[1] == want[1]
    assert not np.signbit(got[0]).any()  # no -0.0 set points


def test_the_allocation_is_the_least_pressure_with_the_commanded_moment():
    """Inside the reachable hexagon: p >= 0 with one group at 0 (the least pressure of each, the
    groups' projections summing to 0) and e @ p = A; turning A by 120 degrees moves each group's
    pressure to the next group. Outside: saturated, clipped at pressure_max."""
    e = projections()
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = rng.uniform(-1.5, 1.5, 2)  # |A| <= 2.2 < 3 cos(30 deg) = 2.6: inside
        p, saturated = command_to_pressures_2d(a, pressure_max=PMAX, projections=e)
        assert not saturated and p.min() == 0.0 and np.all(p >= 0.0)
        assert np.abs(e @ p - a).max() <= 4e-16
        turned, _ = command_to_pressures_2d(
            rot(2 * math.pi / 3) @ a, pressure_max=PMAX, projections=e
        )
        assert np.abs(turned - np.roll(p, 1)).max() <= 1e-5 * PMAX  # the XML's 6-digit sin
    p, saturated = command_to_pressures_2d((0.0, 3.0), pressure_max=PMAX, projections=e)
    assert saturated and p.max() == PMAX and p.min() == 0.0


def test_gamma_per_axis_is_the_steady_moment_per_bar_and_the_batch_reads_row_by_row():
    """Ideal chain: after a command held for 1 s (50 lag time constants) tau = gamma * A on each
    axis to rounding (reached 2e-15): the allocation solves on the model's own projections."""
    twin = Twin2D(IDEAL.replace(hysteresis=BW2), seed=0)
    gain = float(twin.model.actuator_gainprm[0, 0])
    assert np.array_equal(twin.gamma, [gain, gain])
    command = np.array([0.8, -1.1])
    for _ in range(25):
        twin.step(command)
    assert np.allclose(twin.truth().tau, twin.gamma * command, rtol=1e-12, atol=0)
    # a batch's arrays (nsim, ...) read row by row with the single arithmetic
    r, d = twin.readout, twin.data
    mujoco.mj_kinematics(twin.model, d)
    two = [np.stack([v, v]) for v in (d.site_xmat, d.qpos, d.qvel, d.act)]
    for got, one in (
        (r.tip_angles(two[0]), r.tip_angles(d.site_xmat)),
        (r.joint_tip_angles(two[1]), r.joint_tip_angles(d.qpos)),
        (r.tip_rates(two[2]), r.tip_rates(d.qvel)),
        (r.tau(two[3]), r.tau(d.act)),
    ):
        assert got.shape == (2, 2) and np.array_equal(got[0], one) and np.array_equal(got[1], one)
    assert isinstance(r, Readout2D) and r.n == 2 * N and r.reduction.n == N
