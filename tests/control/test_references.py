"""References r1, r2 = r1', r3 = r1'' (Assumption 2): steps, sines, chirps, triangles, random,
blocks and the combined trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from srm.control.references import (
    CombinedConfig,
    Reference,
    blocks_reference,
    chirp_reference,
    combined_reference,
    concatenate,
    random_reference,
    sine_reference,
    step_reference,
    triangle_reference,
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


def test_chirp_has_exact_derivatives_and_sweeps_linearly() -> None:
    a, f0, f1, duration, rate = 0.4, 0.1, 1.0, 40.0, 1000.0
    for fade in (0.0, 5.0):
        ref = chirp_reference(a, f0, f1, duration=duration, rate=rate, fade_in=fade, offset=0.1)
        assert_derivatives(ref, rtol=1e-3)
        assert ref.r1[0] == pytest.approx(0.1, abs=1e-15)  # sin(phi(0)) = 0
    # zero crossings of the un-faded chirp are phi = k pi; phi' is linear in t, so the mean
    # frequency over two neighbouring crossings is that at their midpoint: f = 1 / (2 dt)
    x = ref.commanded - 0.1
    i = np.flatnonzero(np.sign(x[:-1]) != np.sign(x[1:]))
    i = i[x[i] != 0]
    tz = (i + x[i] / (x[i] - x[i + 1])) / rate  # linear interpolation of each crossing
    mid, f_inst = 0.5 * (tz[1:] + tz[:-1]), 0.5 / np.diff(tz)
    np.testing.assert_allclose(f_inst, f0 + (f1 - f0) * mid / duration, rtol=1e-4)
    np.testing.assert_allclose(ref.r1[ref.t >= 5.0], ref.commanded[ref.t >= 5.0], atol=1e-15)


def _raw_triangle(a: float, f: float, t: np.ndarray) -> np.ndarray:
    return a * (4.0 * np.abs(np.mod(f * t - 0.25, 1.0) - 0.5) - 1.0)


def test_triangle_commands_the_raw_wave_and_rounds_its_corners() -> None:
    a, f, rate, corner = 0.5, 0.1, 1000.0, 1.0
    ref = triangle_reference(a, f, duration=40.0, rate=rate, corner=corner, offset=0.2)
    assert_derivatives(ref, rtol=1e-3)
    t = ref.t
    np.testing.assert_allclose(ref.commanded, 0.2 + _raw_triangle(a, f, t), atol=1e-14)
    corners = (np.arange(8) + 0.5) / (2 * f)
    near = (t < corner) | (np.abs(t[:, None] - corners).min(axis=1) < corner / 2)
    np.testing.assert_allclose(ref.r1[~near], ref.commanded[~near], atol=1e-13)
    assert np.all(np.abs(ref.r2[~near]) == pytest.approx(4 * a * f, rel=1e-12))
    # r2 switches +-4Af through a quintic: peak r3 = 2 (4Af) b'(1/2) / corner = 15 A f / corner;
    # r1 at a corner falls short of the raw peak by S c 2 int_0^1/2 b = S c 5/32 = 5/8 A f c
    assert np.abs(ref.r3[t > corner]).max() == pytest.approx(15 * a * f / corner, rel=1e-6)
    k = np.rint(corners * rate).astype(int)
    shortfall = np.abs(ref.commanded[k] - ref.r1[k])
    np.testing.assert_allclose(shortfall, 5 / 8 * a * f * corner, rtol=1e-9)
    assert ref.r1[0] == pytest.approx(0.2, abs=1e-15)  # starts from rest
    assert ref.r2[0] == 0.0 and ref.r3[0] == 0.0
    # the start meets the raw ramp at t = corner with r2 = 4Af, r3 = 0
    c = round(corner * rate)
    assert ref.r1[c] == pytest.approx(ref.commanded[c], abs=1e-14)
    assert ref.r2[c] == pytest.approx(4 * a * f, abs=1e-12) and abs(ref.r3[c]) < 1e-12


def test_triangle_default_corner_is_a_tenth_period_but_at_least_four_samples() -> None:
    # peaks on the sample grid; shortfall (5/8) A f corner
    slow = triangle_reference(0.5, 0.125, duration=16.0, rate=25.0)  # corner = P/10 = 0.8 s
    assert slow.commanded.max() - slow.r1.max() == pytest.approx(5 / 8 * 0.5 * 0.125 * 0.8)
    fast = triangle_reference(0.5, 3.125, duration=0.96, rate=100.0)  # P/10 = 0.032 s < 4 samples
    assert fast.commanded.max() - fast.r1.max() == pytest.approx(5 / 8 * 0.5 * 3.125 * 0.04)


def test_random_reference_is_band_limited_with_the_asked_rms() -> None:
    rms, f_lo, f_hi, duration, rate = 0.2, 0.1, 0.5, 100.0, 25.0
    ref = random_reference(rms, f_lo, f_hi, duration=duration, rate=rate, seed=3)
    x = ref.commanded
    assert np.sqrt(np.mean(x**2)) == pytest.approx(rms, rel=1e-12)
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1 / rate)
    band = (f >= f_lo - 1e-12) & (f <= f_hi + 1e-12)
    assert power[~band].sum() <= 1e-20 * power.sum()
    assert np.all(power[band] == pytest.approx(power[band].mean(), rel=1e-9))  # equal amplitudes
    assert ref.r1[0] == ref.r2[0] == ref.r3[0] == 0.0  # faded in from rest
    fade = 1 / f_lo  # default: one period of the lowest line
    np.testing.assert_allclose(ref.r1[ref.t >= fade], x[ref.t >= fade], atol=1e-15)
    again = random_reference(rms, f_lo, f_hi, duration=duration, rate=rate, seed=3)
    for name in ("r1", "r2", "r3", "commanded"):
        np.testing.assert_array_equal(getattr(ref, name), getattr(again, name))
    other = random_reference(rms, f_lo, f_hi, duration=duration, rate=rate, seed=4)
    assert not np.allclose(other.commanded, x)
    fine = random_reference(rms, f_lo, f_hi, duration=duration, rate=1000.0, seed=3)
    assert_derivatives(fine, rtol=1e-3)
    np.testing.assert_allclose(fine.commanded[::40], x, atol=1e-12)  # the same lines and phases


def test_blocks_alternate_steps_and_sines_continuously() -> None:
    levels, freqs, block, amp = [0.3, -0.2, 0.5], [0.2, 0.5, 1 / 3], 5.0, 0.2
    ref = blocks_reference(levels, freqs, block=block, amplitude=amp, rate=1000.0)
    names = [s.name for s in ref.segments]
    assert names == ["step", "sine"] * len(levels)
    assert_derivatives(ref, rtol=1e-3)
    r2_max, r3_max = np.abs(ref.r2).max(), np.abs(ref.r3).max()
    for seg in ref.segments[1:]:
        k = seg.start  # r1, r2 continuous across the joint k - 1 | k
        assert abs(ref.r1[k] - ref.r1[k - 1]) <= 1.01 * r2_max * ref.dt
        assert abs(ref.r2[k] - ref.r2[k - 1]) <= 1.01 * r3_max * ref.dt
    for i, (seg, f) in enumerate(zip(ref.segments[1::2], freqs, strict=True)):
        n = seg.stop - seg.start  # whole periods nearest the block
        assert n / ref.rate == pytest.approx(max(1, np.floor(block * f + 0.5)) / f, abs=1e-3)
        r = ref.r1[seg.slice]
        assert r[0] == pytest.approx(levels[i], abs=1e-12)  # starts and ends at rest on its level
        assert abs(r[-1] - levels[i]) < 1e-9 and abs(ref.r2[seg.stop - 1]) < 1e-6
        np.testing.assert_allclose(
            ref.commanded[seg.slice],
            levels[i] + amp * np.sin(2 * np.pi * f * np.arange(n) / 1e3),
            atol=1e-12,
        )
    for seg, level in zip(ref.segments[::2], levels, strict=True):
        assert np.all(ref.commanded[seg.slice] == level)


def test_mask_and_rmse_take_every_segment_of_a_name() -> None:
    ref = blocks_reference([0.3, -0.2], [0.2, 0.4], block=5.0, amplitude=0.2, rate=25.0)
    sines = ref.mask("sine")
    expected = np.zeros(ref.n, dtype=bool)
    for seg in ref.segments:
        expected[seg.slice] |= seg.name == "sine"
    np.testing.assert_array_equal(sines, expected)
    np.testing.assert_array_equal(ref.mask("step"), ~sines)
    assert ref.mask().all() and ref.mask("all").all()
    x1 = ref.commanded + np.where(sines, 0.1, 0.0)
    assert ref.rmse(x1, "sine") == pytest.approx(0.1)
    assert ref.rmse(x1, "step") == 0.0
    assert ref.rmse(x1) == pytest.approx(0.1 * np.sqrt(sines.mean()))
    with pytest.raises(ValueError, match="mask"):
        ref.segment("sine")  # two of them: ambiguous
    with pytest.raises(KeyError):
        ref.mask("chirp")


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: chirp_reference(0.1, 0.0, 1.0, duration=10.0), "f0"),
        (lambda: chirp_reference(0.1, 0.1, 12.5, duration=10.0, rate=25.0), "f1"),
        (lambda: chirp_reference(np.nan, 0.1, 1.0, duration=10.0), "amplitude"),
        (lambda: chirp_reference(0.1, 0.1, 1.0, duration=10.0, fade_in=-1.0), "fade_in"),
        (lambda: chirp_reference(0.1, 0.1, 1.0, duration=-10.0), "duration"),
        (lambda: triangle_reference(0.1, 0.1, duration=10.0, corner=5.0), "corner"),
        (lambda: triangle_reference(0.1, 0.1, duration=10.0, corner=0.0), "corner"),
        (lambda: triangle_reference(0.1, 5.0, duration=2.0, rate=25.0), "corner"),
        (lambda: triangle_reference(0.1, 0.0, duration=10.0), "frequency"),
        (lambda: random_reference(0.1, 0.101, 0.105, duration=10.0, seed=0), "no multiple"),
        (lambda: random_reference(0.1, 0.5, 0.2, duration=10.0, seed=0), "f_lo"),
        (lambda: random_reference(0.1, 0.1, 13.0, duration=10.0, seed=0), "f_hi"),
        (lambda: random_reference(0.0, 0.1, 0.5, duration=10.0, seed=0), "rms"),
        (lambda: random_reference(0.1, 0.1, 0.5, duration=10.0, seed=-1), "seed"),
        (lambda: blocks_reference([0.1], [0.1, 0.2], block=5.0, amplitude=0.1), "frequencies"),
        (lambda: blocks_reference([0.1], [20.0], block=5.0, amplitude=0.1), r"frequencies\[0\]"),
        (lambda: blocks_reference([], [], block=5.0, amplitude=0.1), "levels"),
        (lambda: blocks_reference([0.1], [0.1], block=0.0, amplitude=0.1), "block"),
        (lambda: blocks_reference([0.1], [0.1], block=5.0, amplitude=0.1, fade=-1), "fade"),
        (lambda: sine_reference(0.1, 0.1, duration=1.0, fade_out=-1.0), "fade_out"),
    ],
)
def test_bad_new_references_give_clear_errors(make, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make()


# --- preview ----------------------------------------------------------------------------------


def test_a_previewed_sine_is_the_sine_ahead_and_is_scored_against_the_same_command() -> None:
    """r_i(t_k + d) exactly where t_k + d lies inside the reference (a sine without fade: its
    closed form), the last sample held past the end; the command and segments unchanged, and a
    zero preview is the reference itself."""
    from srm.control.references import preview_reference

    ref = sine_reference(0.3, 0.2, duration=10.0, fade_in=0.0)
    ahead = preview_reference(ref, 0.4)  # 10 samples at 25 Hz
    t = np.arange(ref.n) / ref.rate
    w = 2 * np.pi * 0.2
    inner = t + 0.4 < t[-1]
    np.testing.assert_allclose(ahead.r1[inner], 0.3 * np.sin(w * (t[inner] + 0.4)), atol=1e-12)
    np.testing.assert_allclose(ahead.r2[inner], 0.3 * w * np.cos(w * (t[inner] + 0.4)), atol=1e-12)
    assert np.all(ahead.r1[~inner] == ref.r1[-1])
    assert np.array_equal(ahead.commanded, ref.commanded) and ahead.segments == ref.segments
    same = preview_reference(ref, 0.0)
    assert np.array_equal(same.r1, ref.r1) and np.array_equal(same.r3, ref.r3)


def test_preview_needs_a_finite_nonnegative_time() -> None:
    from srm.control.references import preview_reference

    ref = sine_reference(0.3, 0.2, duration=4.0)
    for bad in (-0.1, float("nan"), "0.4"):
        with pytest.raises(ValueError, match="preview"):
            preview_reference(ref, bad)  # type: ignore[arg-type]
