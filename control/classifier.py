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

Real-time detector (``detect_modes``). The causal STFT needs 3.9 s (steps -> sine) and 6 s (back)
to switch: an 8 s window must fill with the new signal before its peak moves. Any method that
resolves frequency with a window (STFT, or a bank of recursive band filters split at w_l: their
envelope time constant is 2 Q / (2 pi w_l) = 2.9 Q s, and they ring on the broadband energy of a
step blend) trades resolution against delay; a short window with a change detector sees that
something changed but, over 1 s, cannot resolve 0.05 Hz from 0.3 Hz either. The reference is
instead a smooth, noise-free, synthesised signal, so its frequency can be read from a few samples:
for r = c + A sin(Omega k + phi) the first difference v_k = r_k - r_{k-1} removes the set point c
and is a sinusoid again, and the discrete energy separation algorithm (DESA-1a, Maragos, Kaiser &
Quatieri 1993) with the Teager-Kaiser operator Psi[x]_k = x_{k-1}^2 - x_{k-2} x_k (centred on k-1:
causal) gives

    a_k = v_k - v_{k-1},   f_k = (rate / 2 pi) arccos(1 - Psi[a]_k / (2 Psi[v]_k))      (1)

exactly (Psi[v] = B^2 sin^2 Omega, Psi[a] = 4 B^2 sin^2(Omega/2) sin^2 Omega), from r_{k-4..k}: a
lag of two samples (0.08 s at 25 Hz), undefined (NaN) where Psi[v] <= 0 (a ramp, a set point).
What decides the delay is then the evidence logic, not the estimator:

* a held set point does not move: M_k = [max(|v_k|, |v_{k-1}|) > rate_tol / rate] (two still
  differences, because a sampled sine peak can give one exact v_k = 0); n_k = M_k (n_{k-1} + 1)
  counts the samples of the current motion episode, f^_k holds the last defined f_k in it (0 at
  rest);
* a step blend moves for ``blend`` = 0.5 s and then stops, a sine never stops: an episode may turn
  high-omega only once it outlasts the blend, n_k >= N_d = ceil(dwell rate), dwell = 0.7 s;
* from rest, whatever its frequency, a faded-in sine starts as a power law (r ~ t^4: quintic
  envelope x sine), on which (1) reads ~ 0.39 / t Hz: at the dwell no shape tells 0.05 Hz from
  0.3 Hz. The onset decision (n_k = N_d) is therefore "a motion that outlasts a blend is an
  oscillation"; (1) then settles on the sine's own frequency and a slow sine turns low-omega,
  within about half its period (the detector's main source of mislabels: the price of 1 s);
* later in the episode an upward switch needs its own proof: a completed half period (time
  between the two latest velocity reversals, H_k; infinite with fewer than two) shorter than
  1 / (2 w_l). A sine faded out to rest reads (1) ~ 0.39 / tau Hz as it stops (tau: time left),
  but it does not reverse again, so a slow sine's fade-out stays low-omega.

The decision rule (mode mu_k, HIGH_OMEGA = 1):

    mu_k = HIGH  <=>  n_k >= N_d  and  f^_k >= w_l  and  (mu_{k-1} = HIGH or n_k = N_d
                                                           or H_k < 1 / (2 w_l))         (2)

It is strictly causal (mu_k depends on r_0..r_k only) and switches within ~0.8 s onto a faded-in
high-band sine and ~0.6 s (the blend and the still confirmation) back to a held set point.
``detect_frequency`` returns f^_k where mu_k = HIGH and 0 elsewhere (the frequency an N-band
table looks up). ``classification_delay(method="desa")`` measures it as the STFT is measured;
``mislabel_rate`` and ``suite_mislabel_rates`` compare the three classifiers on references
labelled by construction.

Two axes (``*_2d``: r (n, 2), column 0 about axis a, column 1 about axis b). ONE mode for both
axes, from the vector reference's spectrum: the twin's hysteretic element is one vector element
with one state (both axes' hat z come from one 2-D network fed both axes), so there is one
reference to classify, not two; and the classification must not depend on the choice of axes.

* STFT: the dominant frequency is the peak of the summed power |X_a(f)|^2 + |X_b(f)|^2 of the two
  mean-removed windows (``magnitude``: its square root), invariant under any constant rotation
  of the axes (|Rot X|^2 = |X|^2); with axis b constant it is argmax |X_a|^2 = argmax |X_a|, the
  planar STFT of axis a. A window is flat only if both axes are (peak-to-peak below flat_tol
  each), and an axis whose window is flat adds no spectrum (its mean-removed window is roundoff,
  as a planar flat window has no frequency): so a constant axis b gives the planar dominant
  frequencies bit for bit (hypot(|X_a|, 0) = |X_a|), and invariance is exact up to roundoff
  except for an axis that moves by less than flat_tol (1e-9 rad) in a window.
* Real-time: every quantity of rule (2) in its vector form, built from rotation invariants (the
  norm, dot and cross products of the reference's first differences v_k (2,)), so a rotation of
  the axes changes the result only by roundoff at its thresholds, and equal, operation for
  operation, to the scalar one when axis b is constant (v_b = 0 exactly): the motion test on the
  speed |v_k|; eq. (1) with the vector Teager energy Psi[v]_k = |v_{k-1}|^2 - v_{k-2} . v_k (the
  axes' Psi summed), exact for any single-frequency motion (a line, an ellipse, a circle: per
  axis Psi[v_i] = B_i^2 sin^2 Omega and Psi[a_i] = 4 sin^2(Omega/2) Psi[v_i], so the ratio is
  the axes' common one); and a velocity reversal is a half turn of the velocity's direction:
  either it turns by more than a quarter turn from one moving sample to the next (a negative dot
  product: a velocity through rest, every planar reversal) or its accumulated turning angle (the
  sum of the signed angles between successive velocities, atan2 of their cross and dot
  products) reaches pi since the last reversal. Both are half a period apart on any ellipse or
  circle (central symmetry: v(t + T/2) = -v(t)), as the planar reversals on a sine. Taking the
  per-axis detector's f^ from the axis with more recent motion energy would also reduce to the
  planar detector, but it picks an axis: it is not rotation invariant (a circle or a 45 deg line
  has no preferred axis).
  With components at several frequencies along orthogonal directions (a figure eight) eq. (1)
  reads cos Omega^ = sum_i w_i cos Omega_i / sum_i w_i, w_i = B_i^2 sin^2 Omega_i (B_i = 2 A_i
  sin(Omega_i / 2), the amplitude of v; w_i ~ (A_i Omega_i^2)^2, the squared acceleration per
  sample): the detector weights a component by its acceleration, the STFT by its amplitude.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from srm.control.references import (
    DEFAULT_BLEND,
    Reference,
    blocks_reference,
    combined_reference,
    concatenate,
    sine_reference,
    step_reference,
)

LOW_OMEGA = 0  # mode index: the low-omega (step-trained) estimator
HIGH_OMEGA = 1  # mode index: the high-omega (sine-trained) estimator
MODE_NAMES = ("low_omega", "high_omega")
W_L = 0.11  # Hz, the paper's classification threshold (Section V.B)
WINDOW = 201  # samples, 8 s at 25 Hz (IV.B)
NFFT = 10_000  # FFT length after zero padding (IV.B: "a resolution of 1e4")
FLAT_TOL = 1.0e-9  # rad, peak-to-peak below which a window holds no oscillation
# The real-time detector (eq. 2 of the module docstring):
# s: a step blend moves for DEFAULT_BLEND = 0.5 s (13 moving samples at 25 Hz plus one still
# confirmation); 0.2 s more (5 samples) keeps a blend low-omega with margin while a faded-in sine,
# which moves measurably ~0.1 s after it starts, is decided by ~0.8 s, inside the 1 s target.
# It is 7.7 % of the period of the slowest high-band sine (1 / w_l = 9.1 s).
DETECT_DWELL = DEFAULT_BLEND + 0.2
# rad/s: a set point "holds" below it. The references are synthesised (a held level is exact to
# roundoff, ~1e-16 rad/sample), and 1e-4 rad/s is 1 mrad in 10 s, far below what the robot
# resolves, while a quintic blend's rate exceeds it over all but a few % of the blend for jumps
# >= 0.01 rad, and at a sine's peak two consecutive differences keep max >= A Omega^2 / 2 per
# sample: >= 1e-4 rad/s for A >= 0.02 rad at 0.11 Hz (A >= 3e-3 rad at 0.3 Hz).
DETECT_RATE_TOL = 1.0e-4
DESA_STENCIL = 5  # samples r_{k-4..k} behind each DESA frequency (eq. 1)
# Psi[v] below this fraction of v_{k-1}^2 is roundoff (a ramp gives ~1e-16 v^2), not a frequency:
# a sine of Omega rad/sample gives Psi[v] >= sin^2(Omega) v_max^2, >= 1e-10 v^2 down to 4e-5 Hz
# at 25 Hz.
DESA_PSI_FLOOR = 1.0e-10
METHODS = ("stft", "desa")  # classifiers: the paper's STFT (offline or causal), the DESA detector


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
    flat: np.ndarray  # bool (n,): the window does not move (peak-to-peak below flat_tol)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.dominant.size) / self.rate


def _check_stft(n: int, rate: float, window: int, nfft: int, causal: bool) -> None:
    """ValueError unless ``rate``, ``window`` and ``nfft`` make an STFT of n samples."""
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
    if isinstance(window, bool) or not isinstance(window, int | np.integer) or window < 3:
        raise ValueError(f"window must be an integer >= 3 samples, got {window!r}")
    if not causal and window % 2 == 0:
        raise ValueError(f"a centred window needs an odd length, got window={window}")
    if isinstance(nfft, bool) or not isinstance(nfft, int | np.integer) or nfft < window:
        raise ValueError(f"nfft must be an integer >= window = {window}, got {nfft!r}")
    if n < window:
        raise ValueError(
            f"reference of {n} samples is shorter than the STFT window of {window} samples "
            f"({window / rate:.2f} s at {rate} Hz); give at least {window} samples"
        )


def _check(r: np.ndarray, rate: float, window: int, nfft: int, causal: bool) -> np.ndarray:
    r = np.asarray(r, dtype=float)
    if r.ndim != 1:
        raise ValueError(f"reference must be 1-D (n,), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must be finite")
    _check_stft(r.size, rate, window, nfft, causal)
    return r


def _as_2d(r: np.ndarray, name: str = "r") -> np.ndarray:
    """r as a finite float array (n, 2), or a ValueError naming ``name``, its shape and (n, 2)."""
    r = np.asarray(r, dtype=float)
    if r.ndim != 2 or r.shape[1] != 2:
        raise ValueError(
            f"{name} must be a 2-D reference of shape (n, 2) (column 0 about axis a, column 1 "
            f"about axis b), got shape {r.shape}"
        )
    if not np.all(np.isfinite(r)):
        raise ValueError(f"{name} must be finite")
    return r


def _stft(
    signals: Sequence[np.ndarray],
    *,
    rate: float,
    window: int,
    nfft: int,
    causal: bool,
    f_max: float,
    flat_tol: float,
    chunk: int,
) -> STFTResult:
    """The STFT of one signal (n,) (planar), or of several (the axes of a vector reference) by
    their summed power, |X| = sqrt(sum_i |X_i|^2); inputs checked by the caller."""
    h = window // 2

    def frames_of(r: np.ndarray) -> np.ndarray:
        if causal:
            padded = np.concatenate([np.full(window - 1, r[0]), r])
        else:
            padded = np.concatenate([np.full(h, r[0]), r, np.full(h, r[-1])])
        return np.lib.stride_tricks.sliding_window_view(padded, window)  # (n, window), a view

    frames = [frames_of(r) for r in signals]
    freqs_all = np.fft.rfftfreq(nfft, d=1.0 / rate)
    keep = int(np.searchsorted(freqs_all, f_max, side="right"))
    n = signals[0].size
    dominant = np.empty(n)
    flat = np.empty(n, dtype=bool)
    magnitude = np.empty((n, keep))
    for lo in range(0, n, chunk):
        parts = []  # per signal: |X| of its mean-removed windows, and which windows are flat
        for fr in frames:
            raw = fr[lo : lo + chunk]
            x = raw - raw.mean(axis=1, keepdims=True)
            parts.append((np.abs(np.fft.rfft(x, nfft, axis=1)), np.ptp(raw, axis=1) < flat_tol))
        if len(parts) == 1:  # planar: the spectrum as it is
            spec, still = parts[0]
        else:
            for s_i, still_i in parts:
                # an axis whose window does not move adds no spectrum (its mean-removed window
                # is roundoff): a constant axis leaves the other's |X| bit for bit (hypot(x, 0)
                # = |x|)
                s_i[still_i] = 0.0
            spec = parts[0][0]
            for s_i, _ in parts[1:]:
                spec = np.hypot(spec, s_i)  # sqrt(|X_a|^2 + |X_b|^2), without overflow
            still = np.logical_and.reduce([still_i for _, still_i in parts])
        dom = freqs_all[np.argmax(spec, axis=1)]
        dom[still] = 0.0
        dominant[lo : lo + chunk] = dom
        flat[lo : lo + chunk] = still
        magnitude[lo : lo + chunk] = spec[:, :keep]
    return STFTResult(
        rate=float(rate),
        window=int(window),
        nfft=int(nfft),
        causal=bool(causal),
        dominant=dominant,
        freqs=freqs_all[:keep].copy(),
        magnitude=magnitude,
        flat=flat,
    )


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
    return _stft(
        [r],
        rate=rate,
        window=window,
        nfft=nfft,
        causal=causal,
        f_max=f_max,
        flat_tol=flat_tol,
        chunk=chunk,
    )


def stft_dominant_frequency_2d(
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
    """Dominant frequency (Hz) of the 2-D reference r (n, 2) at every sample: the peak of the
    summed power |X_a|^2 + |X_b|^2 of the axes' mean-removed windows (``magnitude``: its square
    root).

    One mode for both axes (module docstring, "Two axes"): the twin's hysteretic element is one
    vector element with one state, and the summed power is invariant under any constant rotation
    of the axes (|Rot X|^2 = |X|^2). A window is flat only if both axes are (peak-to-peak below
    ``flat_tol`` each); a flat axis adds no spectrum, so with axis b constant this is
    ``stft_dominant_frequency`` of axis a bit for bit (dominant and flat; magnitude where the
    window moves, 0 where it is flat).
    """
    r = _as_2d(r)
    _check_stft(r.shape[0], rate, window, nfft, causal)
    return _stft(
        [r[:, 0], r[:, 1]],
        rate=rate,
        window=window,
        nfft=nfft,
        causal=causal,
        f_max=f_max,
        flat_tol=flat_tol,
        chunk=chunk,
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


def classify_modes_2d(
    r: np.ndarray,
    *,
    rate: float,
    threshold: float = W_L,
    window: int = WINDOW,
    nfft: int = NFFT,
    causal: bool = False,
) -> np.ndarray:
    """One mode per sample (n,) int8 for both axes of the 2-D reference r (n, 2): LOW_OMEGA where
    the dominant frequency of the summed power spectrum (``stft_dominant_frequency_2d``) is below
    w_l, else HIGH_OMEGA; with axis b constant, ``classify_modes`` of axis a."""
    res = stft_dominant_frequency_2d(
        r, rate=rate, window=window, nfft=nfft, causal=causal, f_max=0.0
    )
    return modes_from_frequency(res.dominant, threshold=threshold)


def _number(name: str, value: float, allowed: str, ok: Callable[[float], bool]) -> float:
    """``value`` as a float, or a ValueError naming the argument, its value and the range."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{name} must be a number {allowed}, got {value!r}")
    if not (math.isfinite(value) and ok(float(value))):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return float(value)


def _check_detect(r: np.ndarray, rate: float) -> tuple[np.ndarray, float]:
    r = np.asarray(r, dtype=float)
    if r.ndim != 1 or r.size == 0:
        raise ValueError(f"reference must be a non-empty 1-D array (n,), got shape {r.shape}")
    if not np.all(np.isfinite(r)):
        raise ValueError("reference must be finite")
    rate = _number("rate", rate, "> 0 Hz", lambda x: x > 0)
    return r, rate


def _check_detect_2d(r: np.ndarray, rate: float) -> tuple[np.ndarray, float]:
    r = _as_2d(r)
    if r.shape[0] == 0:
        raise ValueError("r must hold at least one sample, got shape (0, 2)")
    return r, _number("rate", rate, "> 0 Hz", lambda x: x > 0)


def _desa(r: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """DESA frequency f_k (Hz, NaN where undefined) and first difference v_k (n, d) of r (n, d):
    eq. (1) with the Teager energies summed over the d axes (d = 1: eq. 1 itself)."""
    padded = np.concatenate([np.repeat(r[:1], DESA_STENCIL - 1, axis=0), r])  # at rest before
    v = np.diff(padded, axis=0)  # v[j + 3] = r_j - r_{j-1}
    a = np.diff(v, axis=0)  # a[j + 2] = v_j - v_{j-1}
    # Psi[v]_k = |v_{k-1}|^2 - v_{k-2} . v_k: the axes' Psi summed, invariant under a rotation;
    # a sum over one column (planar) or with a zero column (axis b constant) is exact
    psi_v = np.sum(v[2:-1] ** 2 - v[1:-2] * v[3:], axis=1)
    psi_a = np.sum(a[1:-1] ** 2 - a[:-2] * a[2:], axis=1)
    ok = psi_v > DESA_PSI_FLOOR * np.sum(v[2:-1] ** 2, axis=1)
    ok &= psi_v > 0.0  # v_{k-1} = 0: the floor alone admits Psi[v] = 0
    rho = np.divide(psi_a, 2.0 * psi_v, out=np.full(r.shape[0], np.nan), where=ok)
    ok &= (rho > 0.0) & (rho < 2.0)  # cos(Omega) = 1 - rho must lie in (-1, 1)
    f = np.full(r.shape[0], np.nan)
    f[ok] = np.arccos(1.0 - rho[ok]) * rate / (2.0 * math.pi)
    return f, v[3:]


def desa_frequency(r: np.ndarray, *, rate: float) -> np.ndarray:
    """Instantaneous frequency (Hz) of r (n,) per sample by DESA-1a on its first difference.

    Eq. (1) of the module docstring, from r_{k-4..k} (causal; r held at r_0 before the start):
    exact, up to roundoff, for r = c + A sin(2 pi f t + phi) with 0 < f < rate / 2; NaN where it
    is undefined (a set point, a ramp, Psi[v] <= 0).
    """
    r, rate = _check_detect(r, rate)
    return _desa(r[:, None], rate)[0]


def desa_frequency_2d(r: np.ndarray, *, rate: float) -> np.ndarray:
    """Instantaneous frequency (Hz) per sample of the 2-D reference r (n, 2) by DESA-1a with the
    vector Teager energy Psi[v]_k = |v_{k-1}|^2 - v_{k-2} . v_k (module docstring, "Two axes").

    Rotation invariant; exact, up to roundoff, for any single-frequency motion c + A cos(2 pi f t)
    + B sin(2 pi f t) (A, B (2,): a line, an ellipse, a circle); with axis b constant,
    ``desa_frequency`` of axis a bit for bit; NaN where undefined.
    """
    r, rate = _check_detect_2d(r, rate)
    return _desa(r, rate)[0]


def _detect(
    r: np.ndarray, *, rate: float, threshold: float, dwell: float, rate_tol: float
) -> np.ndarray:
    """Rule (2) on r (n, d) (d = 1: planar; d = 2: the vector form of "Two axes"): the held DESA
    frequency where the reference oscillates at or above ``threshold``, else 0; r checked."""
    nyquist = rate / 2
    threshold = _number(
        "threshold", threshold, f"in (0, rate/2 = {nyquist}) Hz", lambda x: 0 < x < nyquist
    )
    dwell = _number(
        "dwell", dwell, f">= one sample (1/rate = {1 / rate} s)", lambda x: x * rate >= 1
    )
    rate_tol = _number("rate_tol", rate_tol, "> 0 rad/s", lambda x: x > 0)
    f, v = _desa(r, rate)
    speed = np.abs(v[:, 0])
    for i in range(1, v.shape[1]):
        speed = np.hypot(speed, v[:, i])  # |v_k|; exactly |v_a| if v_b = 0 (hypot(x, 0) = |x|)
    big = speed > rate_tol / rate
    moving = big.copy()
    moving[1:] |= big[:-1]  # still only after two still differences (a sampled peak gives one)
    # The velocity's direction u_k = v_k / |v_k| where it moves, against the previous moving
    # sample's: a reversal is a half turn of it (module docstring). Planar, u = +-1: the turn is
    # 0 or a flip (dot < 0), and a flip is a sign change of v, the planar reversal.
    n = v.shape[0]
    u = np.zeros_like(v)
    np.divide(v, speed[:, None], out=u, where=big[:, None])
    last = np.maximum.accumulate(np.where(big, np.arange(n), -1))  # last moving sample <= k
    prev = u[np.maximum(np.concatenate([[-1], last[:-1]]), 0)]  # the one before k
    dot = np.sum(prev * u, axis=1)
    flip = dot < 0.0  # more than a quarter turn within one sample: through rest
    if v.shape[1] == 2:
        cross = prev[:, 0] * u[:, 1] - prev[:, 1] * u[:, 0]
        turn = np.where(flip, 0.0, np.arctan2(cross, dot))  # signed, |turn| <= pi / 2
    else:
        turn = np.zeros(n)
    n_dwell = math.ceil(dwell * rate - 1e-9)
    half_max = 0.5 / threshold  # s: a sine at f >= w_l reverses at least this often
    out = np.zeros(n)
    run, f_hat, seen, turned, last_rev, half, high = 0, 0.0, False, 0.0, -1, math.inf, False
    for k, (mk, fk, bk, flk, tk) in enumerate(
        zip(moving.tolist(), f.tolist(), big.tolist(), flip.tolist(), turn.tolist(), strict=True)
    ):
        if mk:
            run += 1
        else:  # at rest: a new episode starts from nothing
            run, f_hat, seen, turned, last_rev, half = 0, 0.0, False, 0.0, -1, math.inf
        if mk and not math.isnan(fk):  # undefined (a ramp, a joint): hold the last estimate
            f_hat = fk
        if bk:
            if seen:  # a direction to turn from: the episode's previous moving sample
                turned += tk
                if flk or abs(turned) >= math.pi:  # a velocity reversal; two bound a half period
                    if last_rev >= 0:
                        half = (k - last_rev) / rate
                    last_rev = k
                    # keep the turn beyond the half turn (a smooth curve overshoots pi by up to
                    # one sample's turn), so that reversals stay half a period apart on average
                    turned = 0.0 if flk else turned - math.copysign(math.pi, turned)
            seen = True
        high = run >= n_dwell and f_hat >= threshold and (high or run == n_dwell or half < half_max)
        if high:
            out[k] = f_hat
    return out


def detect_frequency(
    r: np.ndarray,
    *,
    rate: float,
    threshold: float = W_L,
    dwell: float = DETECT_DWELL,
    rate_tol: float = DETECT_RATE_TOL,
) -> np.ndarray:
    """Real-time dominant frequency per sample (n,) Hz: the held DESA frequency f^_k where rule
    (2) of the module docstring says the reference oscillates at or above ``threshold``, else 0.

    Strictly causal: sample k depends on r[:k+1] only. ``dwell`` (s): how long a motion must last
    to be an oscillation rather than a step blend; ``rate_tol`` (rad/s): the reference rate below
    which (over two sample differences) a set point holds. ``detect_modes`` thresholds it at
    ``threshold``; an N-band table looks it up in its edges (``Bands.band_of``).
    """
    r, rate = _check_detect(r, rate)
    return _detect(r[:, None], rate=rate, threshold=threshold, dwell=dwell, rate_tol=rate_tol)


def detect_frequency_2d(
    r: np.ndarray,
    *,
    rate: float,
    threshold: float = W_L,
    dwell: float = DETECT_DWELL,
    rate_tol: float = DETECT_RATE_TOL,
) -> np.ndarray:
    """Real-time dominant frequency per sample (n,) Hz of the 2-D reference r (n, 2): rule (2) in
    its vector form, one frequency for both axes (module docstring, "Two axes").

    The motion test on the speed |v_k| (``rate_tol`` rad/s), eq. (1) with the vector Teager
    energy (``desa_frequency_2d``), and a reversal where the velocity's direction has turned by
    half a turn (a flip within one sample, or an accumulated turning angle of pi): all built from
    rotation invariants, so any constant rotation of the axes gives the same result up to
    roundoff, and each is the planar quantity, operation for operation, when axis b is constant,
    so that case is ``detect_frequency`` of axis a bit for bit. This beats running the planar
    detector per axis and taking f^ from the axis with more recent motion energy, which also
    reduces to the planar one but picks an axis, so is not rotation invariant (a circle or a
    45 deg line has no preferred axis). Strictly causal; options as ``detect_frequency``.
    """
    r, rate = _check_detect_2d(r, rate)
    return _detect(r, rate=rate, threshold=threshold, dwell=dwell, rate_tol=rate_tol)


def detect_modes(r: np.ndarray, *, rate: float, **options: float) -> np.ndarray:
    """Real-time mode per sample (n,) int8 (LOW_OMEGA / HIGH_OMEGA) by rule (2) of the module
    docstring: DESA frequency, a motion dwell and a half-period proof for later upward switches
    (``detect_frequency`` at its ``threshold``; ``options`` are its threshold, dwell and
    rate_tol, with its defaults)."""
    f = detect_frequency(r, rate=rate, **options)
    return np.where(f > 0.0, HIGH_OMEGA, LOW_OMEGA).astype(np.int8)


def detect_modes_2d(r: np.ndarray, *, rate: float, **options: float) -> np.ndarray:
    """Real-time mode per sample (n,) int8, one for both axes of the 2-D reference r (n, 2):
    HIGH_OMEGA where ``detect_frequency_2d`` (``options``: its threshold, dwell and rate_tol)
    is > 0, else LOW_OMEGA; with axis b constant, ``detect_modes`` of axis a."""
    f = detect_frequency_2d(r, rate=rate, **options)
    return np.where(f > 0.0, HIGH_OMEGA, LOW_OMEGA).astype(np.int8)


def _modes(
    r: np.ndarray,
    *,
    rate: float,
    method: str,
    causal: bool,
    threshold: float,
    window: int,
    nfft: int,
) -> np.ndarray:
    """Mode schedule of r by ``method``: "stft" (offline or causal) or "desa" (causal only)."""
    if method == "stft":
        return classify_modes(
            r, rate=rate, threshold=threshold, window=window, nfft=nfft, causal=causal
        )
    if method == "desa":
        if not causal:
            raise ValueError("method 'desa' is causal only; got causal=False (allowed: True)")
        return detect_modes(r, rate=rate, threshold=threshold)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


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
    method: str = "stft"  # "stft" (window: its window) or "desa" (window: the DESA stencil)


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
    method: str = "stft",
) -> ClassifierDelay:
    """Measure the classifier's switching delay on step->sine and sine->step switches (footnote 1).

    Step->sine: a set point held for two windows, then a sine faded in over half a period (as in
    the combined reference). Sine->step: ten periods of a sine (ending at an upward zero crossing),
    then a quintic blend to a held level. Worst case over ``frequencies`` and ``levels``.
    ``method`` "stft": the STFT classifier (``causal`` picks the window); "desa": the real-time
    detector ``detect_modes`` (causal only), on the same references (holds of 2 ``window``).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    hold = 2 * window / rate

    def modes(x: np.ndarray) -> np.ndarray:
        return _modes(
            x,
            rate=rate,
            method=method,
            causal=causal,
            threshold=threshold,
            window=window,
            nfft=nfft,
        )

    up, down = [], []
    for f in frequencies:
        n_sine = round(10 / f * rate)
        sine = sine_reference(amplitude, f, duration=n_sine / rate, rate=rate, fade_in=0.5 / f)
        rest = step_reference([0.0], dwell=hold, rate=rate)
        ref = concatenate(rest, sine)
        m = modes(ref.r1)
        up.append(switch_delay(m[: rest.n + n_sine], boundary=rest.n, target=HIGH_OMEGA, rate=rate))
        for level in levels:
            tail = step_reference([level], dwell=hold, rate=rate, initial=0.0)
            ref = concatenate(sine, tail)
            m = modes(ref.r1)
            down.append(switch_delay(m, boundary=sine.n, target=LOW_OMEGA, rate=rate))
    return ClassifierDelay(
        step_to_sine=max(up),
        sine_to_step=max(down),
        rate=float(rate),
        window=int(window) if method == "stft" else DESA_STENCIL,
        causal=bool(causal),
        frequencies=tuple(float(f) for f in frequencies),
        method=method,
    )


# ------------------------------------------------------------------------------------------------
# Mislabel rate: references whose correct mode is known by construction


def mode_labels(
    ref: Reference,
    sine_frequencies: Sequence[float],
    *,
    threshold: float = W_L,
    sine_name: str = "sine",
) -> np.ndarray:
    """Correct mode per sample (n,) int8 of a reference built from named segments.

    Segment i named ``sine_name`` (in order) is HIGH_OMEGA if sine_frequencies[i] >= threshold,
    else LOW_OMEGA; every other sample (step segments, holds) is LOW_OMEGA. Adjacent sines merged
    into one segment by ``concatenate`` take one frequency (give one on their side of w_l).
    """
    threshold = _number("threshold", threshold, "> 0 Hz", lambda x: x > 0)
    sines = [seg for seg in ref.segments if seg.name == sine_name]
    freqs = [float(f) for f in sine_frequencies]
    if len(freqs) != len(sines):
        raise ValueError(
            f"sine_frequencies must give one frequency per {sine_name!r} segment "
            f"({len(sines)}), got {len(freqs)}"
        )
    labels = np.full(ref.n, LOW_OMEGA, dtype=np.int8)
    for seg, f in zip(sines, freqs, strict=True):
        _number("sine_frequencies", f, "> 0 Hz", lambda x: x > 0)
        labels[seg.slice] = HIGH_OMEGA if f >= threshold else LOW_OMEGA
    return labels


def mislabel_rate(
    r: np.ndarray,
    labels: np.ndarray,
    *,
    rate: float,
    method: str = "desa",
    causal: bool = True,
    threshold: float = W_L,
    window: int = WINDOW,
    nfft: int = NFFT,
) -> float:
    """Fraction of the samples of r (n,) whose mode by ``method`` differs from ``labels`` (n,).

    ``method`` "stft" with ``causal`` False (the paper's offline classifier) or True (footnote 1),
    or "desa" (``detect_modes``, causal only).
    """
    m = _modes(
        r,
        rate=rate,
        method=method,
        causal=causal,
        threshold=threshold,
        window=window,
        nfft=nfft,
    )
    labels = np.asarray(labels)
    if labels.shape != m.shape or not np.isin(labels, (LOW_OMEGA, HIGH_OMEGA)).all():
        raise ValueError(
            f"labels must have the reference's shape {m.shape} with values in "
            f"{{{LOW_OMEGA}, {HIGH_OMEGA}}}, got shape {labels.shape} and values "
            f"{np.unique(labels)[:5].tolist()}"
        )
    return float(np.mean(m != labels))


@dataclass(frozen=True)
class MislabelCase:
    """A reference r1 (n,) and its correct mode per sample (n,)."""

    name: str
    r: np.ndarray  # rad
    labels: np.ndarray  # int8


# The suite's step levels: jumps from 0.05 to 1.4 rad within the +-0.8 rad of the experiments.
SUITE_LEVELS = (0.3, -0.2, 0.5, 0.55, -0.4, 0.0, 0.8, -0.6, 0.2, 0.0)  # rad
SUITE_SINES = (0.05, 0.08, 0.12, 0.15, 0.2, 0.3)  # Hz: two below w_l, one just above, three in band
SUITE_HOLD = 10.0  # s of set point around each sine: the switches are part of the test


def mislabel_suite(rate: float = 25.0) -> tuple[MislabelCase, ...]:
    """Labelled references: step sequences held 2, 4-5 and 10-20 s; sines of 0.05..0.3 Hz;
    alternating step/sine blocks; the paper's combined trajectory (Fig. 6).

    Each sine case holds 0 rad for ``SUITE_HOLD`` s, runs 0.5 rad for the whole number of periods
    nearest 60 s (at least 3), faded in and out over half a period, and holds again.
    """
    rate = _number("rate", rate, "> 0 Hz", lambda x: x > 0)
    cases: list[MislabelCase] = []
    lv = SUITE_LEVELS
    for name, levels, dwell in (
        ("steps 2 s", lv, 2.0),
        ("steps 4-5 s", lv, [4.0, 5.0] * 5),
        ("steps 10-20 s", lv[:6], [10.0, 15.0, 20.0, 12.0, 18.0, 10.0]),
    ):
        ref = step_reference(levels, dwell=dwell, rate=rate)
        cases.append(MislabelCase(name, ref.r1, mode_labels(ref, [])))
    for f in SUITE_SINES:
        periods = max(3, math.floor(60.0 * f + 0.5))
        n = round(periods / f * rate)
        sine = sine_reference(
            0.5, f, duration=n / rate, rate=rate, fade_in=0.5 / f, fade_out=0.5 / f
        )
        hold = step_reference([0.0], dwell=SUITE_HOLD, rate=rate, name="hold")
        ref = concatenate(hold, sine, hold)
        cases.append(MislabelCase(f"sine {f:g} Hz", ref.r1, mode_labels(ref, [f])))
    freqs = (0.15, 0.05, 0.2, 0.08, 0.3, 0.12)  # Hz: high and low alternate, then near w_l
    ref = blocks_reference(
        (0.3, -0.2, 0.0, 0.4, -0.3, 0.1), freqs, block=15.0, amplitude=0.3, rate=rate
    )
    cases.append(MislabelCase("blocks", ref.r1, mode_labels(ref, freqs)))
    ref = combined_reference(rate=rate)  # its sines (1/7, 1/6 Hz) form one "sine" segment
    cases.append(MislabelCase("combined", ref.r1, mode_labels(ref, [1.0 / 7.0])))
    return tuple(cases)


def suite_mislabel_rates(
    *,
    rate: float = 25.0,
    method: str = "desa",
    causal: bool = True,
    threshold: float = W_L,
    cases: Sequence[MislabelCase] | None = None,
) -> dict[str, float]:
    """Mislabel rate per case of ``mislabel_suite`` (or ``cases``) and "overall" (the fraction
    of all their samples), for one classifier (``method``, ``causal`` as in ``mislabel_rate``)."""
    cases = mislabel_suite(rate) if cases is None else cases
    out: dict[str, float] = {}
    wrong, total = 0.0, 0
    for c in cases:
        e = mislabel_rate(
            c.r, c.labels, rate=rate, method=method, causal=causal, threshold=threshold
        )
        out[c.name] = e
        wrong += e * c.labels.size
        total += c.labels.size
    out["overall"] = wrong / total
    return out
