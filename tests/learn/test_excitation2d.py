"""The 2-DoF excitation (``excitation_2d``) against its definition: eq. 3 / eq. 4 per axis from
independent streams, and the planar signal in rotating bending planes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from srm.learn.excitation import excitation_2d, sine_excitation, sine_segments, step_excitation

RATE = 25.0  # Hz


def _streams(seed: int) -> list[np.random.Generator]:
    return np.random.default_rng(seed).spawn(2)


@pytest.mark.parametrize("signal", ["step", "sine"])
def test_per_axis_is_the_planar_signal_of_each_stream(signal):
    n = 3000
    a = excitation_2d("per_axis", n, rate=RATE, rng=np.random.default_rng(7), signal=signal)
    planar = step_excitation if signal == "step" else sine_excitation
    first, second = _streams(7)
    assert a.shape == (n, 2)
    np.testing.assert_array_equal(a[:, 0], planar(n, rate=RATE, rng=first))
    np.testing.assert_array_equal(a[:, 1], planar(n, rate=RATE, rng=second))
    assert not np.array_equal(a[:, 0], a[:, 1])


def test_per_axis_steps_keep_eq3_on_each_axis_and_are_independent():
    n = 60_000
    a = excitation_2d("per_axis", n, rate=RATE, rng=np.random.default_rng(1), amplitude=1.5)
    assert np.abs(a).max() <= 1.5  # the square |A_i| <= amplitude
    redraws = []
    for i in range(2):
        k = np.flatnonzero(np.diff(a[:, i]) != 0) + 1
        assert np.diff(np.concatenate([[0], k])).min() == 75  # the 3 s dwell, per axis
        redraws.append(set(k.tolist()))
    # Independent streams: the axes redraw at their own instants, to uncorrelated levels.
    shared = len(redraws[0] & redraws[1]) / min(len(r) for r in redraws)
    assert shared < 0.1
    assert abs(stats.pearsonr(a[:, 0], a[:, 1]).statistic) < 0.1


def test_rotating_plane_steps_turn_the_plane_with_each_redraw():
    n = 40_000
    a = excitation_2d("rotating_plane", n, rate=RATE, rng=np.random.default_rng(3))
    first, second = _streams(3)
    magnitude = step_excitation(n, rate=RATE, rng=first)
    jumps = np.flatnonzero(np.diff(magnitude) != 0) + 1
    starts = np.concatenate([[0], jumps])
    psi = second.uniform(0.0, math.pi, starts.size)  # one angle per eq. 3 segment
    seg = np.searchsorted(starts, np.arange(n), side="right") - 1
    expected = magnitude[:, None] * np.stack([np.cos(psi[seg]), np.sin(psi[seg])], axis=-1)
    np.testing.assert_array_equal(a, expected)
    # The definition's consequences: |A| is the planar magnitude (a disc), the command is constant
    # between redraws and changes plane at each; directions cover the circle uniformly.
    np.testing.assert_allclose(np.hypot(a[:, 0], a[:, 1]), np.abs(magnitude), rtol=1e-15)
    assert np.hypot(a[:, 0], a[:, 1]).max() <= 2.0
    changes = np.flatnonzero(np.any(np.diff(a, axis=0) != 0, axis=1)) + 1
    np.testing.assert_array_equal(changes, jumps)
    direction = np.arctan2(a[starts, 1], a[starts, 0])
    assert stats.kstest(direction, stats.uniform(loc=-math.pi, scale=2 * math.pi).cdf).pvalue > 1e-3


def test_rotating_plane_sines_are_continuous_half_periods_in_turning_planes():
    rate = 100.0  # fine sampling: the continuity bound below is per sample
    n = int(rate * 600)
    a = excitation_2d("rotating_plane", n, rate=rate, rng=np.random.default_rng(5), signal="sine")
    first, second = _streams(5)
    t = np.arange(n) / rate
    segments = sine_segments(t[-1], rng=first)
    magnitude = segments(t)
    np.testing.assert_array_equal(magnitude, sine_excitation(n, rate=rate, rng=_streams(5)[0]))
    psi = second.uniform(0.0, math.pi, segments.start.size)
    seg = np.searchsorted(segments.start, t, side="right") - 1
    np.testing.assert_allclose(a[:, 0], magnitude * np.cos(psi[seg]), rtol=0, atol=0)
    np.testing.assert_allclose(a[:, 1], magnitude * np.sin(psi[seg]), rtol=0, atol=0)
    r = np.hypot(a[:, 0], a[:, 1])
    assert r.max() <= 2.0
    # Continuous: the plane turns only where A = 0, so no sample moves farther than the steepest
    # admissible half sine does in one period.
    assert np.hypot(*np.diff(a, axis=0).T).max() <= 2 * math.pi * 0.167 * 2.0 / rate * 1.001
    # Within each half period the command stays in its plane (a fixed direction, up to sign).
    for i in np.unique(seg)[:-1]:
        rows = a[(seg == i) & (r > 1e-9)]
        if len(rows) > 2:
            cross = rows[:, 0] * math.sin(psi[i]) - rows[:, 1] * math.cos(psi[i])
            assert np.abs(cross).max() < 1e-12
    assert np.unique(np.round(psi, 12)).size == psi.size  # a new plane per half period


@pytest.mark.parametrize("kind", ["per_axis", "rotating_plane"])
@pytest.mark.parametrize("signal", ["step", "sine"])
def test_seeded_and_deterministic(kind, signal):
    def draw(seed):
        return excitation_2d(kind, 800, rate=RATE, rng=np.random.default_rng(seed), signal=signal)

    np.testing.assert_array_equal(draw(11), draw(11))
    assert not np.array_equal(draw(11), draw(12))


def test_options_reach_the_planar_signal():
    a = excitation_2d(
        "per_axis", 20_000, rate=10.0, rng=np.random.default_rng(2), dwell=1.5, amplitude=0.5
    )
    assert np.abs(a).max() <= 0.5
    assert np.diff(np.flatnonzero(np.diff(a[:, 1]) != 0)).min() == 15
    s = excitation_2d(
        "rotating_plane",
        2000,
        rate=RATE,
        rng=np.random.default_rng(2),
        signal="sine",
        amplitude=0.7,
        freq_range=(0.5, 0.6),
    )
    assert np.hypot(s[:, 0], s[:, 1]).max() <= 0.7


def test_bad_arguments_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="kind must be one of"):
        excitation_2d("spiral", 10, rate=RATE, rng=rng)
    with pytest.raises(ValueError, match="signal must be one of"):
        excitation_2d("per_axis", 10, rate=RATE, rng=rng, signal="chirp")
    with pytest.raises(TypeError):
        excitation_2d("per_axis", 10, rate=RATE, rng=rng, signal="sine", dwell=1.0)
    with pytest.raises(ValueError, match="amplitude"):
        excitation_2d("rotating_plane", 10, rate=RATE, rng=rng, signal="sine", amplitude=-1.0)
    with pytest.raises(ValueError, match="n must be"):
        excitation_2d("rotating_plane", 0, rate=RATE, rng=rng)
