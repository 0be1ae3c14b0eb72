"""N bands: (B3)'s band schedule, the N-band blend, and the frequency-aware estimator, against the
two-mode classifier they generalise, closed forms and the torch reference step."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from srm.control.classifier import W_L, classify_modes, detect_frequency, detect_modes
from srm.control.multimodal import (
    FrequencyAwareEstimator,
    MultiModalEstimator,
    band_schedule,
    frequency_feature,
    multi_band_estimator,
)
from srm.control.references import combined_reference, concatenate, sine_reference, step_reference
from srm.learn.bands import MODELS_DIR, load_bands
from srm.learn.estimator import (
    EstimatorConfig,
    LSTMEstimator,
    Normalisation,
    StreamingEstimator,
    TorchStreamingEstimator,
)

RATE = 25.0
FOUR = load_bands(MODELS_DIR / "bands_4.toml")


class Constant:
    """An estimator whose hat z is its band's number: the blend's output is then its weights."""

    def __init__(self, value: float) -> None:
        self.value, self.name = value, f"c{value}"

    def reset(self) -> None:
        pass

    def step(self, x1: float, x2: float, tau: float) -> float:
        return self.value


def _suite() -> np.ndarray:
    ref = combined_reference(rate=RATE)
    return ref.r1


def test_two_bands_at_w_l_are_the_two_mode_classifiers_exactly():
    r = _suite()
    assert np.array_equal(band_schedule(r, rate=RATE, edges=(W_L,)), detect_modes(r, rate=RATE))
    for classifier in ("offline", "causal"):
        expected = classify_modes(r, rate=RATE, causal=classifier == "causal")
        got = band_schedule(r, rate=RATE, edges=(W_L,), classifier=classifier)
        assert np.array_equal(got, expected)


def test_detect_frequency_reads_a_sine_exactly_once_it_is_an_oscillation():
    for f in (0.07, 0.13, 0.25):
        r = sine_reference(0.4, f, duration=40.0, rate=RATE, fade_in=0.0).r1
        fr = detect_frequency(r, rate=RATE, threshold=0.05)
        settled = fr[int(2.0 / f * RATE) :]  # after two periods
        assert np.allclose(settled, f, rtol=0, atol=1e-6)  # DESA: exact up to roundoff


def test_each_sine_goes_to_its_band_and_a_held_set_point_to_the_step_band():
    edges = FOUR.edges
    for f, band in ((0.07, 1), (0.13, 2), (0.25, 3)):
        hold = step_reference([0.2], dwell=10.0, rate=RATE)
        sine = sine_reference(0.3, f, duration=40.0, rate=RATE, offset=0.2, fade_in=0.5)
        ref = concatenate(hold, sine, step_reference([0.2], dwell=10.0, rate=RATE, initial=0.2))
        mu = band_schedule(ref.r1, rate=RATE, edges=edges)
        n0, n1 = hold.r1.size, hold.r1.size + sine.r1.size
        assert np.all(mu[5 : n0 - 1] == 0)  # the first blend moves 0.5 s: shorter than the dwell
        assert np.all(mu[n0 + int(2.0 / f * RATE) : n1 - int(0.5 / f * RATE)] == band)
        assert np.all(mu[n1 + int(1.0 * RATE) :] == 0)  # within 1 s of the sine's end


def test_the_n_band_blend_at_tau_zero_is_the_papers_switch_on_two_bands():
    ref = combined_reference(rate=RATE)
    hard = MultiModalEstimator.from_reference(
        Constant(0.0), Constant(1.0), ref, classifier="realtime"
    )
    blend = multi_band_estimator([Constant(0.0), Constant(1.0)], ref, edges=(W_L,), tau=0.0)
    a = [hard.step(0.0, 0.0, 0.0) for _ in range(ref.r1.size)]
    b = [blend.step(0.0, 0.0, 0.0) for _ in range(ref.r1.size)]
    assert a == b and blend.name == "multi_band"


def test_the_n_band_blend_moves_at_most_a_times_the_spread_per_sample():
    ref = combined_reference(rate=RATE)
    est = multi_band_estimator([Constant(float(b)) for b in range(4)], ref, edges=FOUR.edges)
    z = np.array([est.step(0.0, 0.0, 0.0) for _ in range(ref.r1.size)])
    a = 1.0 - np.exp(-1.0 / (0.5 * RATE))
    assert np.max(np.abs(np.diff(z))) <= a * 3.0 + 1e-12
    assert 0.0 <= z.min() and z.max() <= 3.0


def test_bad_band_inputs_name_the_field():
    ref = combined_reference(rate=RATE)
    with pytest.raises(ValueError, match="need as many estimators"):
        multi_band_estimator([Constant(0.0)], ref, edges=(W_L,))
    with pytest.raises(ValueError, match="edges must be increasing"):
        band_schedule(ref.r1, rate=RATE, edges=(0.2, 0.1))
    with pytest.raises(ValueError, match="classifier must be one of"):
        band_schedule(ref.r1, rate=RATE, edges=(W_L,), classifier="psychic")
    assert np.all(band_schedule(ref.r1, rate=RATE, edges=()) == 0)


def _model(features: tuple[str, ...]) -> LSTMEstimator:
    torch.manual_seed(0)
    n = len(features)
    norm = Normalisation(
        features, tuple(0.1 * i for i in range(n)), tuple(1.0 + i for i in range(n))
    )
    model = LSTMEstimator(EstimatorConfig(features=features, hidden_size=4), norm).double()
    return model.eval()


def test_the_frequency_aware_estimator_is_the_torch_step_fed_the_detectors_frequency():
    ref = combined_reference(rate=RATE)
    model = _model(("x1", "x2", "f_ref"))
    est = FrequencyAwareEstimator.from_reference(StreamingEstimator(model), ref, threshold=0.05)
    torch_step = TorchStreamingEstimator(model)
    f = frequency_feature(ref.r1, rate=RATE, threshold=0.05)
    assert np.array_equal(est.f_ref, f) and f.max() > 0.05
    rng = np.random.default_rng(1)
    for k in range(600):
        x1, x2 = rng.normal(size=2)
        assert est.step(x1, x2, 0.0) == pytest.approx(
            torch_step.step(x1, x2, f_ref=float(f[k])),
            rel=0,
            abs=1e-13,  # N m; the numpy step folds the z-scores in
        )


def test_an_estimator_without_f_ref_keeps_its_step_and_a_frequency_one_needs_it():
    plain = _model(("x1", "x2"))
    a = StreamingEstimator(plain)
    b = TorchStreamingEstimator(plain)
    assert a.step(0.3, -0.1) == pytest.approx(b.step(0.3, -0.1), rel=1e-12)
    with pytest.raises(ValueError, match="must read 'f_ref'"):
        FrequencyAwareEstimator(a, np.zeros(10))
    aware = StreamingEstimator(_model(("x1", "x2", "f_ref")))
    with pytest.raises(ValueError, match="takes f_ref"):
        aware.step(0.1, 0.2)
    est = FrequencyAwareEstimator(aware, np.zeros(2))
    est.step(0.0, 0.0, 0.0), est.step(0.0, 0.0, 0.0)
    with pytest.raises(IndexError, match="holds 2 samples"):
        est.step(0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite frequencies"):
        FrequencyAwareEstimator(aware, np.array([np.nan]))
