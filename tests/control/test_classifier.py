"""The STFT classifier of paper IV.B: dominant frequency, modes, the causal variant's delay."""

from __future__ import annotations

import numpy as np
import pytest
from srm.control.classifier import (
    HIGH_OMEGA,
    LOW_OMEGA,
    W_L,
    classification_delay,
    classify_modes,
    stft_dominant_frequency,
    switch_delay,
)
from srm.control.references import combined_reference, sine_reference, step_reference

RATE = 25.0


@pytest.mark.parametrize("f0", [0.05, 0.1, 0.12, 0.2])
@pytest.mark.parametrize("causal", [False, True])
def test_pure_sines_get_the_right_mode(f0: float, causal: bool) -> None:
    """Every sample right once the window resolves w_l: 16 s (401 samples at 25 Hz).

    The paper's 8 s window resolves only about 1/8 s = 0.125 Hz; see the next test.
    """
    ref = sine_reference(0.5, f0, duration=120.0, rate=RATE, phase=0.3)
    modes = classify_modes(ref.r1, rate=RATE, window=401, causal=causal)
    inner = modes[401:-401]  # away from the ends, where the window sees the held end values
    expected = LOW_OMEGA if f0 < W_L else HIGH_OMEGA
    assert np.all(inner == expected)


@pytest.mark.parametrize("f0, least", [(0.05, 0.75), (0.2, 1.0), (1 / 7, 1.0), (1 / 6, 1.0)])
def test_paper_window_classifies_sines_away_from_the_threshold(f0: float, least: float) -> None:
    ref = sine_reference(0.5, f0, duration=120.0, rate=RATE, phase=0.3)
    res = stft_dominant_frequency(ref.r1, rate=RATE)
    inner = slice(201, -201)
    modes = np.where(res.dominant[inner] < W_L, LOW_OMEGA, HIGH_OMEGA)
    expected = LOW_OMEGA if f0 < W_L else HIGH_OMEGA
    assert np.mean(modes == expected) >= least
    if f0 > 0.13:  # well resolved: the peak sits on the sine's frequency
        assert np.abs(res.dominant[inner] - f0).max() < 0.02


@pytest.mark.parametrize("causal", [False, True])
def test_step_sequences_are_low_omega(causal: bool) -> None:
    ref = step_reference([0.4, -0.3, 0.7, -0.6, 0.3, 0.0], dwell=10.0, rate=RATE)
    modes = classify_modes(ref.r1, rate=RATE, causal=causal)
    assert np.all(modes == LOW_OMEGA)


def test_constant_reference_is_a_set_point() -> None:
    res = stft_dominant_frequency(np.full(300, 0.2), rate=RATE)
    assert np.all(res.dominant == 0.0)


def test_spectrogram_shape_and_resolution() -> None:
    ref = sine_reference(0.5, 0.2, duration=40.0, rate=RATE)
    res = stft_dominant_frequency(ref.r1, rate=RATE, f_max=1.0)
    assert res.magnitude.shape == (ref.n, res.freqs.size)
    assert res.freqs[1] - res.freqs[0] == pytest.approx(RATE / 10_000)
    assert res.freqs[-1] <= 1.0
    k = ref.n // 2
    assert res.freqs[np.argmax(res.magnitude[k])] == pytest.approx(res.dominant[k])


def test_causal_variant_uses_only_the_past() -> None:
    ref = combined_reference(rate=RATE)
    r = ref.r1.copy()
    cut = 1800
    a = stft_dominant_frequency(r, rate=RATE, causal=True).dominant
    r[cut:] = np.random.default_rng(0).normal(size=r.size - cut)
    b = stft_dominant_frequency(r, rate=RATE, causal=True).dominant
    assert np.array_equal(a[:cut], b[:cut])
    c = stft_dominant_frequency(r, rate=RATE, causal=False).dominant
    assert not np.array_equal(c[cut - 100 : cut], a[cut - 100 : cut])  # centred looks ahead


def test_causal_variant_switches_within_its_reported_delay() -> None:
    delay = classification_delay(rate=RATE)
    assert 0 < delay.step_to_sine < 201 / RATE and 0 < delay.sine_to_step
    ref = combined_reference(rate=RATE)
    boundary = ref.segment("sine").start
    causal = classify_modes(ref.r1, rate=RATE, causal=True)
    d = switch_delay(causal[ref.segment("sine")], boundary=0, target=HIGH_OMEGA, rate=RATE)
    assert 0 < d <= delay.step_to_sine
    assert np.all(causal[: boundary + 1] == LOW_OMEGA)  # no early switch: it never looks ahead
    offline = classify_modes(ref.r1, rate=RATE, causal=False)
    d_off = switch_delay(offline[ref.segment("sine")], boundary=0, target=HIGH_OMEGA, rate=RATE)
    assert d_off < d  # the paper's centred window switches earlier (at the boundary or before)
    assert np.all(offline[boundary:] == HIGH_OMEGA)


def test_switch_delay_counts_from_the_boundary() -> None:
    m = np.array([0, 0, 0, 1, 0, 1, 1, 1])
    assert switch_delay(m, boundary=2, target=1, rate=10.0) == pytest.approx(0.3)
    assert switch_delay(m, boundary=6, target=1, rate=10.0) == pytest.approx(-0.1)
    assert switch_delay(np.array([1, 0]), boundary=0, target=1, rate=1.0) == np.inf


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"r": np.zeros(200)}, "shorter than the STFT window of 201"),
        ({"r": np.zeros(400), "window": 200}, "odd"),
        ({"r": np.zeros(400), "nfft": 100}, "nfft"),
        ({"r": np.zeros(400), "rate": 0.0}, "rate"),
        ({"r": np.zeros((2, 300))}, "1-D"),
        ({"r": np.full(300, np.nan)}, "finite"),
    ],
)
def test_bad_inputs_give_clear_errors(kwargs: dict, match: str) -> None:
    args = {"rate": RATE, **kwargs}
    r = args.pop("r")
    with pytest.raises(ValueError, match=match):
        stft_dominant_frequency(r, **args)


def test_bad_threshold() -> None:
    with pytest.raises(ValueError, match="threshold"):
        classify_modes(np.zeros(300), rate=RATE, threshold=0.0)
