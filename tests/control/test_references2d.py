"""2-D references in tip-angle space (theta_a, theta_b): circles, ellipses, the figure eight,
steps in rotating bending planes and planar references lifted onto a plane, against their closed
forms and their own derivatives (paper Assumption 2 per axis)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from srm.control.references import (
    Reference,
    Reference2D,
    Segment,
    circle_reference,
    combined_reference,
    concatenate,
    concatenate_2d,
    ellipse_reference,
    figure_eight_reference,
    lift_reference,
    quintic_blend,
    rotating_steps_reference,
    sine_reference,
    step_reference,
)

from tests.control.test_references import assert_derivatives

FINE = 1000.0  # Hz: central differences resolve the derivatives (fades included) to ~3e-5


def assert_derivatives_2d(ref: Reference2D, *, rtol: float) -> None:
    """Each axis' r2, r3 are the time derivatives of its r1, r2 (the planar check per axis)."""
    for i in (0, 1):
        assert_derivatives(ref.axis(i), rtol=rtol)


def test_circle_is_the_closed_form_faded_in_from_rest() -> None:
    radius, f, fade = 0.4, 0.1, 2.0
    ref = circle_reference(radius, f, duration=20.0, rate=FINE, fade_in=fade)
    t = ref.t
    w0 = 2 * math.pi * f
    w, dw, ddw = quintic_blend(t / fade)
    dw, ddw = dw / fade, ddw / fade**2
    cs, sn = np.cos(w0 * t), np.sin(w0 * t)
    u = np.stack([cs, sn], 1)  # radial
    v = np.stack([-sn, cs], 1)  # tangential
    # (w R u)' = R (w' u + w w0 v), (w R u)'' = R (w'' u + 2 w' w0 v - w w0^2 u)
    np.testing.assert_allclose(ref.r1, radius * w[:, None] * u, rtol=0, atol=1e-15)
    r2 = radius * (dw[:, None] * u + w0 * w[:, None] * v)
    r3 = radius * (ddw[:, None] * u + 2 * w0 * dw[:, None] * v - w0**2 * w[:, None] * u)
    np.testing.assert_allclose(ref.r2, r2, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ref.r3, r3, rtol=0, atol=1e-13)
    assert np.all(ref.r1[0] == 0.0) and np.all(ref.r2[0] == 0.0) and np.all(ref.r3[0] == 0.0)
    after = t >= fade  # the circle itself: bending angle R, speed R w0, centripetal R w0^2
    np.testing.assert_allclose(np.linalg.norm(ref.r1[after], axis=1), radius, rtol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(ref.r2[after], axis=1), radius * w0, rtol=1e-14)
    np.testing.assert_allclose(ref.r3[after], -(w0**2) * ref.r1[after], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.commanded, radius * u, rtol=0, atol=1e-15)  # un-faded
    assert_derivatives_2d(ref, rtol=1e-4)
    assert ref.name == "circle" and ref.segments == (Segment("circle", 0, ref.n),)


def test_circle_direction_center_and_phase() -> None:
    ccw = circle_reference(0.3, 0.2, duration=10.0, center=(0.1, -0.05), phase=0.4)
    cw = circle_reference(0.3, 0.2, duration=10.0, center=(0.1, -0.05), phase=0.4, clockwise=True)
    np.testing.assert_array_equal(cw.r1[:, 0], ccw.r1[:, 0])
    np.testing.assert_allclose(cw.r1[:, 1] + 0.05, -(ccw.r1[:, 1] + 0.05), atol=1e-15)
    assert np.all(ccw.r1[0] == (0.1, -0.05))  # from rest at the centre
    # counter-clockwise: from a towards b, the angular momentum r1 x r2 about the centre is > 0
    p = ccw.r1 - (0.1, -0.05)
    assert np.all((p[1:, 0] * ccw.r2[1:, 1] - p[1:, 1] * ccw.r2[1:, 0]) > 0)


def test_ellipse_tilted_is_the_closed_form_and_the_circle_its_special_case() -> None:
    a, b, f, tilt, c = 0.5, 0.2, 0.25, 0.7, (0.05, 0.1)
    ref = ellipse_reference(a, b, f, duration=8.0, rate=FINE, tilt=tilt, center=c, fade_in=0.0)
    t, w0 = ref.t, 2 * math.pi * f
    rot = np.array([[math.cos(tilt), -math.sin(tilt)], [math.sin(tilt), math.cos(tilt)]])
    own = np.stack([a * np.cos(w0 * t), b * np.sin(w0 * t)], 1)
    np.testing.assert_allclose(ref.r1, c + own @ rot.T, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.r3, -(w0**2) * (ref.r1 - c), rtol=0, atol=1e-14)
    # in its own axes the ellipse is (x / a)^2 + (y / b)^2 = 1
    back = (ref.r1 - c) @ rot
    np.testing.assert_allclose((back[:, 0] / a) ** 2 + (back[:, 1] / b) ** 2, 1.0, rtol=1e-14)
    assert_derivatives_2d(ref, rtol=1e-4)
    faded = ellipse_reference(a, b, f, duration=8.0, rate=FINE, tilt=tilt, fade_out=2.0)
    assert_derivatives_2d(faded, rtol=1e-4)
    # the last sample is one period dt before the end: w = b(u) < 10 u^3, w' < 30 u^2 / fade_out
    u = faded.dt / 2.0
    assert np.linalg.norm(faded.r1[-1]) <= 10 * u**3 * a
    assert np.linalg.norm(faded.r2[-1]) <= 30 * u**2 / 2.0 * a + 10 * u**3 * a * w0
    circle = circle_reference(0.3, 0.2, duration=10.0, phase=0.1)
    same = ellipse_reference(0.3, 0.3, 0.2, duration=10.0, phase=0.1, name="circle")
    for name in ("r1", "r2", "r3", "commanded"):
        np.testing.assert_array_equal(getattr(circle, name), getattr(same, name))


def test_figure_eight_is_a_one_to_two_lissajous_from_the_origin() -> None:
    a, b, f = 0.4, 0.2, 0.125
    ref = figure_eight_reference(a, b, f, duration=16.0, rate=FINE, fade_in=1.0)
    t, w0 = ref.t, 2 * math.pi * f
    raw = np.stack([a * np.sin(w0 * t), b * np.sin(2 * w0 * t)], 1)
    np.testing.assert_allclose(ref.commanded, raw, rtol=0, atol=1e-15)
    after = t >= 1.0
    np.testing.assert_allclose(ref.r1[after], raw[after], rtol=0, atol=1e-15)
    r3 = np.stack([-(w0**2) * raw[:, 0], -4 * w0**2 * raw[:, 1]], 1)
    np.testing.assert_allclose(ref.r3[after], r3[after], rtol=0, atol=1e-14)
    assert np.all(ref.r1[0] == 0.0) and np.all(ref.commanded[0] == 0.0)  # no jump at the start
    assert_derivatives_2d(ref, rtol=1e-4)

    # b crosses zero twice as often as a: 1:2
    def crossings(x: np.ndarray) -> int:
        return int(np.sum(np.sign(x[:-1]) * np.sign(x[1:]) < 0))

    assert crossings(ref.commanded[1:, 1]) == 2 * crossings(ref.commanded[1:, 0]) + 1
    # the crossing point: both lobes pass the origin at t = P/2 with velocities +-(a w0, 2 b w0)
    k = round(0.5 / f * FINE)
    np.testing.assert_allclose(ref.r2[k], (-a * w0, 2 * b * w0), rtol=1e-12)
    tilted = figure_eight_reference(a, b, f, duration=16.0, tilt=math.pi / 2)
    plain = figure_eight_reference(a, b, f, duration=16.0)
    np.testing.assert_allclose(tilted.r1, plain.r1 @ np.array([[0, 1], [-1, 0]]), atol=1e-15)


def test_rotating_steps_hold_points_in_their_planes_on_straight_quintic_blends() -> None:
    levels, planes, dwell, blend = [0.4, 0.4, 0.3, 0.0], [0.0, math.pi / 2, 2.5, 1.0], 3.0, 0.5
    ref = rotating_steps_reference(levels, planes, dwell=dwell, rate=FINE, blend=blend)
    points = np.array(
        [[lv * math.cos(p), lv * math.sin(p)] for lv, p in zip(levels, planes, strict=True)]
    )
    t = ref.t
    prev = np.zeros(2)
    for i, p in enumerate(points):
        held = (t >= i * dwell + blend) & (t < (i + 1) * dwell)
        np.testing.assert_allclose(ref.r1[held], np.broadcast_to(p, (held.sum(), 2)), atol=1e-15)
        assert np.all(ref.commanded[(t >= i * dwell) & (t < (i + 1) * dwell)] == p)
        # the blend: r1 = prev + (p - prev) b(u), a straight line in tip-angle space
        during = (t >= i * dwell) & (t < i * dwell + blend)
        b, db, _ = quintic_blend((t[during] - i * dwell) / blend)
        np.testing.assert_allclose(ref.r1[during], prev + np.outer(b, p - prev), atol=1e-15)
        np.testing.assert_allclose(ref.r2[during], np.outer(db / blend, p - prev), atol=1e-13)
        jump = np.linalg.norm(p - prev)
        peak = np.linalg.norm(ref.r3[during], axis=1).max()
        assert peak == pytest.approx(10 / math.sqrt(3) * jump / blend**2, rel=1e-3)
        prev = p
    assert_derivatives_2d(ref, rtol=1e-3)
    # each axis is the planar step reference of its components, bit for bit
    for i in (0, 1):
        planar = step_reference(list(points[:, i]), dwell=dwell, rate=FINE, blend=blend)
        for name in ("r1", "r2", "r3", "commanded"):
            np.testing.assert_array_equal(getattr(ref.axis(i), name), getattr(planar, name))


def test_a_lifted_planar_reference_at_plane_zero_is_the_planar_one_on_axis_a() -> None:
    planar = combined_reference(rate=25.0)
    lifted = lift_reference(planar, 0.0)
    a = lifted.axis(0)
    for name in ("r1", "r2", "r3", "commanded"):
        np.testing.assert_array_equal(getattr(a, name), getattr(planar, name))
        assert np.all(getattr(lifted.axis(1), name) == 0.0)
    assert lifted.segments == planar.segments and lifted.rate == planar.rate
    x1 = planar.commanded + 0.01 * np.sin(np.arange(planar.n))
    x1_2d = np.stack([x1, np.zeros(planar.n)], 1)
    for seg in ("step", "sine", None):
        assert lifted.rmse(x1_2d, seg, axis=0) == planar.rmse(x1, seg)
        assert lifted.rmse(x1_2d, seg) == planar.rmse(x1, seg)  # b contributes exactly 0


@pytest.mark.parametrize("plane", [0.3, math.pi / 2, -2.0])
def test_a_lifted_reference_lies_in_its_plane(plane: float) -> None:
    planar = sine_reference(0.5, 0.2, duration=10.0, rate=FINE, fade_in=1.0)
    lifted = lift_reference(planar, plane, name="sine_lifted")
    u = np.array([math.cos(plane), math.sin(plane)])
    for name in ("r1", "r2", "r3", "commanded"):
        np.testing.assert_allclose(getattr(lifted, name), np.outer(getattr(planar, name), u))
    # perpendicular component zero, bending angle the planar |r1|
    np.testing.assert_allclose(lifted.r1 @ np.array([-u[1], u[0]]), 0.0, atol=1e-16)
    np.testing.assert_allclose(np.linalg.norm(lifted.r1, axis=1), np.abs(planar.r1), rtol=1e-15)
    assert_derivatives_2d(lifted, rtol=1e-4)
    assert lifted.name == "sine_lifted"


def test_rmse_is_the_tip_angle_distance_and_per_axis() -> None:
    ref = circle_reference(0.3, 0.2, duration=10.0)
    rng = np.random.default_rng(0)
    x1 = ref.commanded + rng.normal(scale=(0.02, 0.01), size=(ref.n, 2))
    ea, eb = ref.rmse(x1, axis=0), ref.rmse(x1, axis=1)
    assert ref.rmse(x1) == pytest.approx(math.hypot(ea, eb), rel=1e-14)
    assert ea == pytest.approx(np.sqrt(np.mean((x1[:, 0] - ref.commanded[:, 0]) ** 2)))
    assert ref.rmse(ref.r1, commanded=False) == 0.0 and ref.rmse(ref.r1) > 0.0
    with pytest.raises(ValueError, match="shape"):
        ref.rmse(x1[:, 0])
    with pytest.raises(ValueError, match="axis"):
        ref.rmse(x1, axis=2)


def test_from_axes_and_concatenate_2d() -> None:
    a = step_reference([0.2, 0.0], dwell=2.0)
    b = sine_reference(0.1, 0.5, duration=4.0, fade_in=0.5, name="step")
    ref = Reference2D.from_axes(a, b, name="mixed")
    np.testing.assert_array_equal(ref.axis(1).r1, b.r1)
    joined = concatenate_2d(ref, lift_reference(step_reference([0.0], dwell=2.0), 0.0))
    assert joined.n == ref.n + 50 and joined.segments == (Segment("step", 0, joined.n),)
    assert joined.name == "mixed"
    np.testing.assert_array_equal(
        joined.axis(0).r1, concatenate(a, step_reference([0.0], dwell=2.0)).r1
    )
    with pytest.raises(ValueError, match="rate and length"):
        Reference2D.from_axes(a, step_reference([0.1], dwell=2.0))
    with pytest.raises(ValueError, match="rate"):
        concatenate_2d(ref, lift_reference(step_reference([0.0], dwell=2.0, rate=50.0)))
    with pytest.raises(ValueError, match="at least one"):
        concatenate_2d()


def test_2d_reference_arrays_are_read_only_copies() -> None:
    r1 = np.zeros((5, 2))
    ref = Reference2D(25.0, r1, r1, r1)
    r1[0, 0] = 1.0
    assert ref.r1[0, 0] == 0.0
    with pytest.raises(ValueError):
        ref.r1[0, 0] = 1.0
    assert ref.commanded is ref.r1 and ref.duration == 0.2


@pytest.mark.parametrize(
    "make, match",
    [
        (
            lambda: Reference2D(25.0, np.zeros(3), np.zeros(3), np.zeros(3)),
            r"r1 must be .*\(n, 2\)",
        ),
        (lambda: Reference2D(25.0, np.zeros((3, 2)), np.zeros((4, 2)), np.zeros((3, 2))), "share"),
        (lambda: Reference2D(25.0, np.full((3, 2), np.inf), *[np.zeros((3, 2))] * 2), "finite"),
        (lambda: Reference2D(0.0, *[np.zeros((3, 2))] * 3), "rate"),
        (
            lambda: Reference2D(25.0, *[np.zeros((3, 2))] * 3, commanded=np.zeros((2, 2))),
            "commanded",
        ),
        (lambda: Reference2D(25.0, *[np.zeros((3, 2))] * 3, (Segment("x", 0, 4),)), "ends at"),
        (lambda: circle_reference(0.0, 0.1, duration=10.0), "radius"),
        (lambda: circle_reference(-0.1, 0.1, duration=10.0), "radius"),
        (lambda: circle_reference(0.3, 12.5, duration=10.0, rate=25.0), "frequency"),
        (lambda: circle_reference(0.3, 0.1, duration=10.01), "whole number"),
        (lambda: circle_reference(0.3, 0.1, duration=10.0, fade_in=-1.0), "fade_in"),
        (lambda: circle_reference(0.3, 0.1, duration=10.0, center=(0.1,)), "center"),
        (lambda: circle_reference(0.3, 0.1, duration=10.0, center=(0.1, math.nan)), "center"),
        (lambda: ellipse_reference(0.0, 0.0, 0.1, duration=10.0), "both be 0"),
        (lambda: ellipse_reference(0.1, math.inf, 0.1, duration=10.0), "semi_b"),
        (lambda: ellipse_reference(0.1, 0.1, 0.1, duration=10.0, tilt=math.nan), "tilt"),
        (lambda: figure_eight_reference(0.1, 0.1, 7.0, duration=10.0, rate=25.0), "2 x freq"),
        (lambda: figure_eight_reference(math.nan, 0.1, 0.1, duration=10.0), "amplitude_a"),
        (lambda: rotating_steps_reference([0.1, 0.2], [0.0], dwell=2.0), "planes"),
        (lambda: rotating_steps_reference([], [], dwell=2.0), "levels"),
        (lambda: rotating_steps_reference([0.1], [math.inf], dwell=2.0), r"planes\[0\]"),
        (lambda: rotating_steps_reference([0.1], [0.0], dwell=0.1), "dwell"),
        (lambda: rotating_steps_reference([0.1], [0.0], dwell=2.0, initial=(0, 1, 2)), "initial"),
        (lambda: lift_reference(step_reference([0.1], dwell=2.0), math.nan), "plane"),
    ],
)
def test_bad_2d_references_give_clear_errors(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


def test_axis_and_segment_lookup() -> None:
    ref = lift_reference(combined_reference(rate=25.0))
    assert ref.segment("sine") == combined_reference(rate=25.0).segment("sine")
    assert ref.mask("step").sum() == 1500
    with pytest.raises(ValueError, match="axis"):
        ref.axis(2)
    with pytest.raises(KeyError):
        ref.segment("circle")
    assert isinstance(ref.axis(1), Reference)
    shifted = dataclasses.replace(ref, name="renamed")
    assert shifted.name == "renamed" and shifted.n == ref.n
