"""The STFT classifier of paper IV.B: the dominant frequency of the reference per sample -> mode.

At sample k a ``window``-sample stretch of the reference (201 samples = 8 s at 25 Hz), centred on k
(offline, non-causal: the paper's choice, the reference being known in advance) or ending at k
(causal, online: the paper's footnote 1), has its mean removed, is zero-padded to ``nfft`` = 1e4
points (0.0025 Hz bins at 25 Hz) and Fourier transformed (rectangular window, as in the paper);
the dominant frequency is the bin of largest magnitude. A window in which the reference does not
move (peak-to-peak below ``flat_tol``) has no dominant frequency; it is reported as 0 Hz (a set
point). Beyond the ends the reference is held at its first/last value (at rest before it starts).
Mode: low-omega if the dominant frequency is below w_l = 0.11 Hz, else high-omega.

An 8 s window resolves frequencies only to about 1/8 s = 0.125 Hz, so a pure sine within about
0.02 Hz of w_l is classified sample by sample with errors (0.1 Hz: about half the samples high,
0.12 Hz: about a third low); 12-16 s windows classify 0.05, 0.1, 0.12 and 0.2 Hz without error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from srm.control.references import concatenate, sine_reference, step_reference

LOW_OMEGA = 0  # mode index: the low-omega (step-trained) estimator
HIGH_OMEGA = 1  # mode index: the high-omega (sine-trained) estimator
MODE_NAMES = ("low_omega", "high_omega")
W_L = 0.11  # Hz, the paper's classification threshold (Section V.B)
WINDOW = 201  # samples, 8 s at 25 Hz (IV.B)
NFFT = 10_000  # FFT length after zero padding (IV.B: "a resolution of 1e4")
FLAT_TOL = 1.0e-9  # rad, peak-to-peak below which a window holds no oscillation


@dataclass(frozen=True)
class STFTResult:
    """Dominant frequency per sample (n,) and the spectrogram |X| (n, nf) up to ``f_max``."""

    rate: float  # Hz
    window: int  # samples
    nfft: int
    causal: bool
    dominant: np.ndarray  # Hz, (n,)
    freqs: np.ndarray  # Hz, (nf,): the bins kept in ``magnitude``
    magnitude: np.ndarray  # rad (DFT magnitude of the mean-removed window), (n, nf)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.dominant.size) / self.rate


def _check(r: np.ndarray, rate: float, window: int, nfft: int, causal: bool) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"reference must be 1-D (n,), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must be finite")
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 3:
        raise ValueError(f"window must be an integer >= 3 samples, got {window!r}")
    if not causal and window % 2 == 0:
        raise ValueError(f"a centred window needs an odd length, got window={window}")
    if isinstance(nfft, bool) or not isinstance(nfft, int | np.integer) or nfft < window:
        raise ValueError(f"nfft must be an integer >= window = {window}, got {nfft!r}")
    if r.size < window:
        raise ValueError(
            f"reference of {r.size} samples is shorter than the STFT window of {window} samples "
            f"({window / rate:.2f} s at {rate} Hz); give at least {window} samples"
        )
    return r


def stft_dominant_frequency(
    r: np.ndarray,
    *,
    rate: float,
    window: int = WINDOW,
    nfft: int = NFFT,
    causal: bool = False,
    f_max: float = 1.0,
    flat_tol: float = FLAT_TOL,
    chunk: int = 512,
) -> STFTResult:
    """Dominant frequency (Hz) of reference r (n,) at every sample by STFT (paper IV.B, Fig. 3)."""
    r = _check(r, rate, window, nfft, causal)
    if causal:
        padded = np.concatenate([np.full(window - 1, r[0]), r])
    else:
        h = window // 2
        padded = np.concatenate([np.full(h, r[0]), r, np.full(h, r[-1])])
    frames = np.lib.stride_tricks.sliding_window_view(padded, window)  # (n, window), a view
    freqs_all = np.fft.rfftfreq(nfft, d=1.0 / rate)
    keep = int(np.searchsorted(freqs_all, f_max, side="right"))
    n = r.size
    dominant = np.empty(n)
    magnitude = np.empty((n, keep))
    for lo in range(0, n, chunk):
        x = frames[lo : lo + chunk]
        x = x - x.mean(axis=1, keepdims=True)
        spec = np.abs(np.fft.rfft(x, nfft, axis=1))
        dom = freqs_all[np.argmax(spec, axis=1)]
        dom[np.ptp(frames[lo : lo + chunk], axis=1) < flat_tol] = 0.0
        dominant[lo : lo + chunk] = dom
        magnitude[lo : lo + chunk] = spec[:, :keep]
    return STFTResult(
        rate=float(rate),
        window=int(window),
        nfft=int(nfft),
        causal=bool(causal),
        dominant=dominant,
        freqs=freqs_all[:keep].copy(),
        magnitude=magnitude,
    )


def modes_from_frequency(dominant: np.ndarray, *, threshold: float = W_L) -> np.ndarray:
    """LOW_OMEGA where the dominant frequency is below ``threshold`` (Hz), else HIGH_OMEGA."""
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be > 0 Hz, got {threshold!r}")
    return np.where(np.asarray(dominant) < threshold, LOW_OMEGA, HIGH_OMEGA).astype(np.int8)


def classify_modes(
    r: np.ndarray,
    *,
    rate: float,
    threshold: float = W_L,
    window: int = WINDOW,
    nfft: int = NFFT,
    causal: bool = False,
) -> np.ndarray:
    """Mode per sample (n,) int8: LOW_OMEGA below w_l, else HIGH_OMEGA (paper IV.B)."""
    res = stft_dominant_frequency(r, rate=rate, window=window, nfft=nfft, causal=causal, f_max=0.0)
    return modes_from_frequency(res.dominant, threshold=threshold)


def switch_delay(modes: np.ndarray, *, boundary: int, target: int, rate: float) -> float:
    """Seconds from sample ``boundary`` until ``modes`` equals ``target`` for good (inf if never).

    Negative when the classifier switches before the boundary (the centred window looks ahead).
    """
    modes = np.asarray(modes)
    wrong = np.flatnonzero(modes != target)
    if wrong.size == 0:
        first = 0
    elif wrong[-1] == modes.size - 1:
        return float("inf")
    else:
        first = int(wrong[-1]) + 1
    return (first - boundary) / rate


@dataclass(frozen=True)
class ClassifierDelay:
    """Worst switching delays (s) over the tested conditions, and the settings they hold for."""

    step_to_sine: float  # s, from the start of a (faded-in) sine after a held set point
    sine_to_step: float  # s, from the end of a sine to the low-omega mode at a held set point
    rate: float  # Hz
    window: int  # samples
    causal: bool
    frequencies: tuple[float, ...]  # Hz, the sine frequencies tried


def classification_delay(
    *,
    rate: float = 25.0,
    window: int = WINDOW,
    nfft: int = NFFT,
    threshold: float = W_L,
    causal: bool = True,
    frequencies: tuple[float, ...] = (1.0 / 7.0, 0.15, 1.0 / 6.0),
    amplitude: float = 0.6,
    levels: tuple[float, ...] = (-0.6, 0.0, 0.6),
) -> ClassifierDelay:
    """Measure the classifier's switching delay on step->sine and sine->step switches (footnote 1).

    Step->sine: a set point held for two windows, then a sine faded in over half a period (as in
    the combined reference). Sine->step: ten periods of a sine (ending at an upward zero crossing),
    then a quintic blend to a held level. Worst case over ``frequencies`` and ``levels``.
    """
    hold = 2 * window / rate
    up, down = [], []
    for f in frequencies:
        n_sine = round(10 / f * rate)
        sine = sine_reference(amplitude, f, duration=n_sine / rate, rate=rate, fade_in=0.5 / f)
        rest = step_reference([0.0], dwell=hold, rate=rate)
        ref = concatenate(rest, sine)
        m = classify_modes(
            ref.r1, rate=rate, threshold=threshold, window=window, nfft=nfft, causal=causal
        )
        up.append(switch_delay(m[: rest.n + n_sine], boundary=rest.n, target=HIGH_OMEGA, rate=rate))
        for level in levels:
            tail = step_reference([level], dwell=hold, rate=rate, initial=0.0)
            ref = concatenate(sine, tail)
            m = classify_modes(
                ref.r1, rate=rate, threshold=threshold, window=window, nfft=nfft, causal=causal
            )
            down.append(switch_delay(m, boundary=sine.n, target=LOW_OMEGA, rate=rate))
    return ClassifierDelay(
        step_to_sine=max(up),
        sine_to_step=max(down),
        rate=float(rate),
        window=int(window),
        causal=bool(causal),
        frequencies=tuple(float(f) for f in frequencies),
    )
