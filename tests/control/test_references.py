"""References r1, r2 = r1', r3 = r1'' (Assumption 2): steps, sines and the combined trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from srm.control.references import (
    CombinedConfig,
    Reference,
    combined_reference,
    concatenate,
    sine_reference,
    step_reference,
)


def assert_derivatives(ref: Reference, *, rtol: float) -> None:
    """r2 and r3 are the time derivatives of r1 and r2 (central differences at the sample rate).

    r3 is continuous but has kinks (the quintic's jerk jumps at the blend ends), where a central
    difference of r2 is off by up to a quarter of one sample's change of r3.
    """
    dt = ref.dt
    d1 = (ref.r1[2:] - ref.r1[:-2]) / (2 * dt)
    d2 = (ref.r2[2:] - ref.r2[:-2]) / (2 * dt)
    assert np.abs(d1 - ref.r2[1:-1]).max() <= rtol * np.abs(ref.r2).max()
    kink = 0.25 * np.abs(np.diff(ref.r3)).max()
    assert np.abs(d2 - ref.r3[1:-1]).max() <= rtol * np.abs(ref.r3).max() + kink


def test_step_reference_has_consistent_derivatives_and_holds_levels() -> None:
    ref = step_reference([0.5, -0.3, 0.0], dwell=4.0, rate=1000.0, blend=0.5)
    assert_derivatives(ref, rtol=1e-3)
    for i, level in enumerate([0.5, -0.3, 0.0]):
        held = slice(int((4 * i + 0.5) * 1000) + 1, int(4 * (i + 1) * 1000))
        assert np.all(ref.r1[held] == pytest.approx(level, abs=1e-12))
        assert np.abs(ref.r2[held]).max() < 1e-12
    # the quintic's peak acceleration 10 / sqrt(3) |jump| / blend^2
    assert np.abs(ref.r3).max() == pytest.approx(10 / np.sqrt(3) * 0.8 / 0.25, rel=1e-3)


def test_sine_reference_derivatives_with_and_without_fade_in() -> None:
    for fade in (0.0, 3.0):
        ref = sine_reference(0.6, 1 / 7, duration=20.0, rate=1000.0, fade_in=fade, phase=0.2)
        assert_derivatives(ref, rtol=1e-3)
    faded = sine_reference(0.6, 1 / 7, duration=20.0, rate=25.0, fade_in=3.5)
    assert faded.r1[0] == faded.r2[0] == faded.r3[0] == 0.0  # starts from rest


def test_combined_reference_is_a_step_segment_then_a_sine_segment() -> None:
    ref = combined_reference(rate=25.0)
    assert [s.name for s in ref.segments] == ["step", "sine"]
    step, sine = ref.segment("step"), ref.segment("sine")
    assert step.start == 0 and step.stop == sine.start and sine.stop == ref.n
    assert (step.stop - step.start) / ref.rate == 60.0
    assert np.abs(ref.r1).max() <= 0.8
    # r1, r2, r3 continuous: no sample-to-sample jump beyond what the derivatives allow
    assert np.abs(np.diff(ref.r1)).max() <= 1.01 * np.abs(ref.r2).max() * ref.dt
    assert np.abs(np.diff(ref.r2)).max() <= 1.01 * np.abs(ref.r3).max() * ref.dt
    # the sine segment's zero crossings are those of 1/7 Hz then 1/6 Hz (eq. 4's high band)
    r = ref.r1[sine]
    ups = np.flatnonzero((r[:-1] < 0) & (r[1:] >= 0)) / ref.rate
    periods = np.diff(ups)
    assert periods[:3] == pytest.approx(7.0, abs=0.05)
    assert periods[-3:] == pytest.approx(6.0, abs=0.05)
    fine = combined_reference(rate=500.0)
    assert_derivatives(fine, rtol=2e-3)


def test_rmse_per_segment() -> None:
    ref = combined_reference(rate=25.0)
    x1 = ref.r1.copy()
    x1[ref.segment("sine")] += 0.1
    assert ref.rmse(x1, "step", commanded=False) == 0.0
    assert ref.rmse(x1, "sine", commanded=False) == pytest.approx(0.1)
    n_sine = ref.segment("sine").stop - ref.segment("sine").start
    assert ref.rmse(x1, commanded=False) == pytest.approx(0.1 * np.sqrt(n_sine / ref.n))


def test_a_perfectly_tracked_blend_scores_the_blend_against_the_raw_step() -> None:
    # x1 = the blended r1 exactly: against the raw steps each jump J costs
    # J^2 blend int_0^1 (1 - b)^2 du = J^2 blend 181/462 of squared error (b: the quintic blend).
    levels, dwell, blend, rate = [0.4, -0.3, 0.7, 0.0], 5.0, 0.5, 2000.0
    ref = step_reference(levels, dwell=dwell, blend=blend, rate=rate)
    jumps = np.diff([0.0, *levels])
    mse = np.sum(jumps**2) * blend * 181.0 / 462.0 / (len(levels) * dwell)
    assert ref.rmse(ref.r1) == pytest.approx(np.sqrt(mse), rel=2e-3)
    assert ref.rmse(ref.r1, commanded=False) == 0.0
    assert np.all(ref.commanded[: round(dwell * rate)] == levels[0])  # raw: on from t = 0


def test_a_faded_sine_is_commanded_without_its_fade() -> None:
    ref = sine_reference(0.3, 0.2, duration=10.0, rate=25.0, fade_in=2.5)
    t = ref.t
    np.testing.assert_allclose(ref.commanded, 0.3 * np.sin(2 * np.pi * 0.2 * t), atol=1e-15)
    assert ref.rmse(ref.commanded) == 0.0
    assert ref.rmse(ref.r1) > 0.0
    joined = concatenate(step_reference([0.2], dwell=2.0, rate=25.0), ref)
    np.testing.assert_array_equal(joined.commanded[50:], ref.commanded)


def test_concatenate_merges_and_checks_rates() -> None:
    a = step_reference([0.2], dwell=2.0, rate=25.0)
    b = step_reference([0.0], dwell=2.0, rate=25.0, initial=0.2)
    ab = concatenate(a, b)
    assert ab.segments == (type(a.segments[0])("step", 0, 100),)
    with pytest.raises(ValueError, match="rate"):
        concatenate(a, step_reference([0.0], dwell=2.0, rate=50.0))


def test_reference_arrays_are_read_only() -> None:
    ref = step_reference([0.2], dwell=2.0)
    with pytest.raises(ValueError):
        ref.r1[0] = 1.0


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: step_reference([], dwell=1.0), "levels"),
        (lambda: step_reference([0.1], dwell=0.2, blend=0.5), "dwell"),
        (lambda: step_reference([0.1], dwell=1.0, rate=-1.0), "rate"),
        (lambda: step_reference([0.1], dwell=1.0, blend=0.0), "blend"),
        (lambda: sine_reference(0.1, 20.0, duration=1.0, rate=25.0), "frequency"),
        (lambda: sine_reference(0.1, 0.1, duration=1.01, rate=25.0), "whole number"),
        (lambda: sine_reference(0.1, 0.1, duration=1.0, fade_in=-1.0), "fade_in"),
        (lambda: CombinedConfig(step_levels=(0.2, 0.1)), "end at 0"),
        (lambda: Reference(25.0, np.zeros(3), np.zeros(3), np.zeros(2)), "share one shape"),
        (lambda: Reference(25.0, np.full(3, np.nan), np.zeros(3), np.zeros(3)), "finite"),
    ],
)
def test_bad_references_give_clear_errors(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()
