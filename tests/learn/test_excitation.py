"""Statistics of the paper's excitation signals (eq. 3 steps, eq. 4 sines)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy import stats
from srm.learn.excitation import sine_excitation, sine_segments, step_excitation

RATE = 25.0  # Hz, the sensor rate


def _redraws(a: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.diff(a) != 0) + 1


def test_step_redraw_probability_dwell_and_range():
    n = 200_000
    a = step_excitation(n, rate=RATE, rng=np.random.default_rng(1))
    k = _redraws(a)
    dwell = 75  # 3 s at 25 Hz
    gaps = np.diff(np.concatenate([[0], k]))
    assert gaps.min() == dwell  # never earlier than 3 s, and often exactly then (p = 0.05)
    # Eligible samples: from dwell after each update to the next update (inclusive), or the end.
    starts = np.concatenate([[0], k]) + dwell
    ends = np.concatenate([k, [n - 1]])
    eligible = np.sum(np.maximum(ends - starts + 1, 0))
    p_hat = len(k) / eligible
    assert abs(p_hat - 0.05) < 0.005
    # Waiting time beyond the dwell is geometric with mean (1 - p) / p = 19 samples.
    assert abs(np.mean(gaps - dwell) - 19.0) < 2.0
    levels = a[np.concatenate([[0], k])]
    assert levels.min() >= -2.0 and levels.max() <= 2.0
    assert stats.kstest(levels, stats.uniform(loc=-2.0, scale=4.0).cdf).pvalue > 1e-3


def test_step_dwell_scales_with_rate_and_options():
    a = step_excitation(50_000, rate=10.0, rng=np.random.default_rng(2), dwell=1.5, amplitude=0.5)
    gaps = np.diff(_redraws(a))
    assert gaps.min() == 15
    assert np.abs(a).max() <= 0.5


def test_step_is_seeded():
    a = step_excitation(2000, rate=RATE, rng=np.random.default_rng(3))
    b = step_excitation(2000, rate=RATE, rng=np.random.default_rng(3))
    c = step_excitation(2000, rate=RATE, rng=np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sine_is_continuous_with_half_period_redraws():
    rate = 200.0  # fine sampling so that the zero crossings are resolved
    n = int(rate * 1200)
    a = sine_excitation(n, rate=rate, rng=np.random.default_rng(5))
    assert np.abs(a).max() <= 2.0
    # Continuity: no step larger than the steepest admissible sine moves in one sample.
    assert np.abs(np.diff(a)).max() <= 2 * np.pi * 0.167 * 2.0 / rate * 1.001
    # Each segment is a half sine: |A| rises from 0 and falls back to 0, so the local minima of |A|
    # are the redraw instants, half a period of the segment's frequency apart.
    m = np.abs(a)
    zeros = np.flatnonzero((m[1:-1] <= m[:-2]) & (m[1:-1] < m[2:])) + 1
    zeros = np.concatenate([[0], zeros])
    half = np.diff(zeros) / rate
    assert half.min() >= 0.5 / 0.167 - 2 / rate and half.max() <= 0.5 / 0.1 + 2 / rate
    freqs = 0.5 / half
    assert freqs.min() < 0.105 and freqs.max() > 0.16  # the whole range is drawn
    for lo, hi in itertools.pairwise(zeros):
        seg = a[lo + 1 : hi]
        assert np.all(seg >= -1e-12) or np.all(seg <= 1e-12)  # one sign per half period
        # the segment is A1 sin(pi s / T): compare with a half sine of its own peak and length
        s = np.arange(1, hi - lo) / (hi - lo)
        peak = seg[np.argmax(np.abs(seg))]
        np.testing.assert_allclose(seg, peak * np.sin(np.pi * s), atol=0.03 * abs(peak) + 1e-9)
    peaks = np.array([np.abs(a[lo:hi]).max() for lo, hi in itertools.pairwise(zeros)])
    assert peaks.max() > 1.8 and peaks.min() < 0.3  # |A1| ~ U[0, 2]
    signs = np.array([np.sign(a[(lo + hi) // 2]) for lo, hi in itertools.pairwise(zeros)])
    assert 0.35 < np.mean(signs > 0) < 0.65  # A1 ~ U[-2, 2]: both signs


def test_sine_segments_tile_time_and_match_signal():
    rng = np.random.default_rng(6)
    seg = sine_segments(600.0, rng=rng)
    np.testing.assert_allclose(seg.end[:-1], seg.start[1:])
    assert seg.start[0] == 0.0 and seg.end[-1] > 600.0
    assert np.all((seg.freq >= 0.1) & (seg.freq <= 0.167))
    assert np.all(np.abs(seg.amplitude) <= 2.0)
    np.testing.assert_allclose(seg(seg.start[1:]), 0.0, atol=1e-12)  # zero at every redraw
    t = np.arange(2000) / RATE
    a = sine_excitation(2000, rate=RATE, rng=np.random.default_rng(7))
    again = sine_segments(t[-1], rng=np.random.default_rng(7))(t)
    np.testing.assert_array_equal(a, again)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"p_update": 0.0}, "p_update"),
        ({"dwell": -1.0}, "dwell"),
        ({"amplitude": 0.0}, "amplitude"),
        ({"rate": 0.0}, "rate"),
    ],
)
def test_step_rejects_bad_options(kwargs, name):
    args = {"rate": RATE, "rng": np.random.default_rng(0), **kwargs}
    with pytest.raises(ValueError, match=name):
        step_excitation(10, **args)


def test_sine_rejects_bad_frequency_range():
    with pytest.raises(ValueError, match="freq_range"):
        sine_excitation(10, rate=RATE, rng=np.random.default_rng(0), freq_range=(0.2, 0.1))
    with pytest.raises(ValueError, match="n must be"):
        sine_excitation(0, rate=RATE, rng=np.random.default_rng(0))
