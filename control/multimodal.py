"""The multi-modal hat z of paper IV.B: the classifier's mode selects which estimator is used.

Every estimator is stepped on every sample with the same inputs, whichever mode is active, so at a
switch the newly selected network already has a hidden state warmed up on the whole history
(bumpless switching: nothing is reset or re-initialised). The modes are a per-sample schedule
computed from the reference by one of ``CLASSIFIERS``: "offline", the paper's STFT over a window
centred on each sample (the reference is known in advance); "causal", the same STFT over a window
ending at each sample (footnote 1); "realtime", ``detect_modes``, causal and switching within
about 0.8 s. The causal ones use only past reference samples at each sample, which is exactly what
a real-time classifier would output.

Two axes: the same switch over ``controller.Estimator2D``s (hat z (2,)), with ONE mode for both
axes from the 2-D classifier of the vector reference (``classify_modes_2d``,
``detect_modes_2d``): ``from_reference`` with a ``Reference2D``. The twin's hysteretic element is
one vector element with one state, so both axes' hat z come from one 2-D network fed both axes:
one mode selects it for both, never one network per axis.

Beyond two modes: (B0)-(B2) blend N estimators, (B3) gives the band of a sample for a bands table
(``srm.learn.bands``), ``multi_band_estimator`` blends N band networks by (B1) over it, and
``FrequencyAwareEstimator`` is one network reading the detector's frequency instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from srm.control.classifier import (
    HIGH_OMEGA,
    LOW_OMEGA,
    NFFT,
    W_L,
    WINDOW,
    classify_modes,
    classify_modes_2d,
    detect_frequency,
    detect_modes,
    detect_modes_2d,
    stft_dominant_frequency,
)
from srm.control.estimators import Estimator
from srm.control.references import Reference, Reference2D

CLASSIFIERS = ("offline", "causal", "realtime")


class Switchable(Protocol):
    """What the switch steps: an ``Estimator`` (floats -> hat z, N m) or a
    ``controller.Estimator2D`` ((2,) arrays -> hat z (2,)); all of one kind."""

    name: str

    def reset(self) -> None: ...

    def step(self, x1: Any, x2: Any, tau: Any) -> Any: ...


def mode_schedule(
    reference: Reference | Reference2D,
    *,
    classifier: str = "offline",
    threshold: float = W_L,
    window: int = WINDOW,
    nfft: int = NFFT,
) -> np.ndarray:
    """The mode per sample (n,) int8 of ``reference`` by ``classifier`` (one of CLASSIFIERS): of
    ``r1`` (n,) by the planar classifier, or one mode for both axes of a ``Reference2D``'s r1
    (n, 2) by the 2-D one (summed power spectrum; vector DESA); ``window``, ``nfft``: the STFT's."""
    if classifier not in CLASSIFIERS:
        raise ValueError(f"classifier must be one of {CLASSIFIERS}, got {classifier!r}")
    two = isinstance(reference, Reference2D)
    if classifier == "realtime":
        detect = detect_modes_2d if two else detect_modes
        return detect(reference.r1, rate=reference.rate, threshold=threshold)
    classify = classify_modes_2d if two else classify_modes
    return classify(
        reference.r1,
        rate=reference.rate,
        threshold=threshold,
        window=window,
        nfft=nfft,
        causal=classifier == "causal",
    )


class MultiModalEstimator:
    """hat z_k = estimators[modes[k]].step(...) with all estimators stepped (bumpless switch);
    planar ``Estimator``s or 2-D ``controller.Estimator2D``s (hat z (2,), one mode for both)."""

    name = "multi_modal"

    def __init__(self, estimators: Sequence[Switchable], modes: np.ndarray) -> None:
        """``estimators[i]`` serves mode i (LOW_OMEGA = 0, HIGH_OMEGA = 1); ``modes`` is (n,)."""
        self.estimators = tuple(estimators)
        if len(self.estimators) < 1:
            raise ValueError("MultiModalEstimator needs at least one estimator")
        modes = np.asarray(modes)
        if modes.ndim != 1 or modes.size == 0 or not np.issubdtype(modes.dtype, np.integer):
            raise ValueError(f"modes must be a non-empty 1-D integer array, got {modes.dtype}")
        if modes.min() < 0 or modes.max() >= len(self.estimators):
            raise ValueError(
                f"modes must lie in [0, {len(self.estimators) - 1}] (one per estimator), got "
                f"[{modes.min()}, {modes.max()}]"
            )
        self.modes = tuple(int(m) for m in modes)
        self.reset()

    @classmethod
    def from_reference(
        cls,
        low: Switchable,
        high: Switchable,
        reference: Reference | Reference2D,
        *,
        classifier: str = "offline",
        threshold: float = W_L,
        window: int = WINDOW,
        nfft: int = NFFT,
    ) -> MultiModalEstimator:
        """Low-/high-omega estimators switched by ``classifier`` (one of CLASSIFIERS) on
        ``reference.r1`` (``mode_schedule``): planar ``Estimator``s on a ``Reference``, or
        ``Estimator2D``s on a ``Reference2D`` (one mode for both axes); ``window`` and ``nfft``
        are the STFT's."""
        modes = mode_schedule(
            reference, classifier=classifier, threshold=threshold, window=window, nfft=nfft
        )
        est: list[Switchable | None] = [None, None]
        est[LOW_OMEGA], est[HIGH_OMEGA] = low, high
        return cls(est, modes)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Reset every estimator and rewind the mode schedule to sample 0."""
        for e in self.estimators:
            e.reset()
        self.k = 0
        self.active = self.modes[0]
        self.outputs: tuple[Any, ...] = (0.0,) * len(self.estimators)

    def step(self, x1: Any, x2: Any, tau: Any) -> Any:
        """Step all estimators with sample k's inputs; return the active one's hat z (N m; (2,)
        about axes a, b for 2-D estimators)."""
        if self.k >= len(self.modes):
            raise IndexError(
                f"the mode schedule holds {len(self.modes)} samples; sample {self.k} requested"
            )
        self.outputs = tuple(e.step(x1, x2, tau) for e in self.estimators)
        self.active = self.modes[self.k]
        self.k += 1
        return self.outputs[self.active]


# ---------------------------------------------------------------------------------------------
# Blending: N estimators weighted per sample, the hard switch as one case
#
# Every estimator is stepped on every sample (as above); the estimate is
#
#     hat z_k = sum_b w_{k,b} hat z_{b,k},   w_{k,b} >= 0,   sum_b w_{k,b} = 1          (B0)
#
# with the weight schedule w (n, N) computed from the reference by one of two laws:
#
# * ``smoothed_switch_weights``, a first-order move toward the classifier's band mu_k:
#
#     w_0 = e_{mu_0},  w_k = w_{k-1} + a (e_{mu_k} - w_{k-1}),  a = 1 - exp(-1 / (tau_b rate))  (B1)
#
#   tau_b = 0 gives a = 1, w_k = e_{mu_k}: the hard switch (``MultiModalEstimator``). For tau_b > 0
#   a switch moves the estimate by at most a max_{b,c} |hat z_b - hat z_c| per sample: bumpless by
#   construction, whatever the networks disagree by. Default tau_b = 0.5 s: a mode changes because
#   the reference changed, and the reference's own transitions (step blends, sine fade-ins) take
#   0.5 s, so the estimate changes on the time scale of what caused it.
# * ``spectral_weights``, the classifier's evidence itself: the share of the reference's STFT
#   energy (mean-removed window, as the classifier's) that falls in each band,
#
#     w_{k,b} = E_{k,b} / sum_c E_{k,c},   E_{k,b} = sum_{f in [f_{b-1}, f_b)} |X_k(f)|^2    (B2)
#
#   with band edges 0 = f_0 < f_1 < ... < f_N = inf; a window in which the reference does not move
#   has no energy and gives all weight to band 0 (a set point is the step band's). The hard switch
#   on the dominant frequency is (B2)'s argmax.


def _weights_check(weights: np.ndarray, n_estimators: int) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 2 or w.shape[0] == 0 or w.shape[1] != n_estimators:
        raise ValueError(
            f"weights must be (n, {n_estimators}) (one column per estimator), got {w.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError("weights must be finite and >= 0")
    sums = w.sum(axis=1)
    if np.any(np.abs(sums - 1.0) > 1e-9):
        bad = int(np.argmax(np.abs(sums - 1.0)))
        raise ValueError(f"weights must sum to 1 on every sample; sample {bad} sums to {sums[bad]}")
    return w


class BlendedEstimator:
    """(B0): hat z_k = sum_b weights[k, b] hat z_b, every estimator stepped on every sample."""

    name = "blended"

    def __init__(self, estimators: Sequence[Estimator], weights: np.ndarray) -> None:
        """``estimators[b]`` serves band b; ``weights`` (n, N): one row per sample."""
        self.estimators = tuple(estimators)
        if len(self.estimators) < 1:
            raise ValueError("BlendedEstimator needs at least one estimator")
        self.weights = _weights_check(weights, len(self.estimators))
        self.reset()

    def reset(self) -> None:
        """Reset every estimator and rewind the weight schedule to sample 0."""
        for e in self.estimators:
            e.reset()
        self.k = 0
        self.outputs: tuple[float, ...] = (0.0,) * len(self.estimators)

    def step(self, x1: float, x2: float, tau: float) -> float:
        """Step all estimators with sample k's inputs; return their blend (N m)."""
        if self.k >= self.weights.shape[0]:
            raise IndexError(
                f"the weight schedule holds {self.weights.shape[0]} samples; "
                f"sample {self.k} requested"
            )
        self.outputs = tuple(e.step(x1, x2, tau) for e in self.estimators)
        w = self.weights[self.k]
        self.k += 1
        # a zero weight contributes exactly nothing (so the hard switch is exactly the switch)
        return float(sum(wb * zb for wb, zb in zip(w, self.outputs, strict=True) if wb != 0.0))


BLEND_TAU = 0.5  # s, tau_b of (B1): the reference's own transition time (references.DEFAULT_BLEND)


def smoothed_switch_weights(
    modes: np.ndarray, *, n_bands: int, rate: float, tau: float = BLEND_TAU
) -> np.ndarray:
    """(B1): weights (n, n_bands) moving toward the classifier's band with time constant tau (s);
    tau = 0 is the hard switch."""
    m = np.asarray(modes)
    if m.ndim != 1 or m.size == 0 or not np.issubdtype(m.dtype, np.integer):
        raise ValueError(f"modes must be a non-empty 1-D integer array, got {m.dtype} {m.shape}")
    if not (isinstance(n_bands, int) and n_bands >= 1):
        raise ValueError(f"n_bands must be an integer >= 1, got {n_bands!r}")
    if m.min() < 0 or m.max() >= n_bands:
        raise ValueError(f"modes must lie in [0, {n_bands - 1}], got [{m.min()}, {m.max()}]")
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be > 0 Hz, got {rate!r}")
    if not (np.isfinite(tau) and tau >= 0):
        raise ValueError(f"tau must be >= 0 s, got {tau!r}")
    target = np.eye(n_bands)[m]
    if tau == 0:
        return target
    a = 1.0 - np.exp(-1.0 / (tau * rate))
    w = np.empty_like(target)
    w[0] = target[0]
    for k in range(1, m.size):
        w[k] = w[k - 1] + a * (target[k] - w[k - 1])
    return w / w.sum(axis=1, keepdims=True)  # (B1) keeps the sum; this only removes rounding


def spectral_weights(
    r: np.ndarray,
    *,
    rate: float,
    edges: Sequence[float] = (W_L,),
    window: int = WINDOW,
    nfft: int = NFFT,
    causal: bool = False,
) -> np.ndarray:
    """(B2): each band's share of the reference's STFT energy per sample, (n, len(edges) + 1);
    ``edges`` (Hz): the band boundaries f_1 < ... < f_{N-1}."""
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise ValueError(f"edges must be one or more band boundaries > 0 Hz, got {edges!r}")
    if np.any(np.diff(e) <= 0):
        raise ValueError(f"edges must increase, got {edges!r}")
    nyquist = rate / 2.0
    if e[-1] >= nyquist:
        raise ValueError(f"edges must lie below the Nyquist frequency {nyquist} Hz, got {edges!r}")
    res = stft_dominant_frequency(
        r, rate=rate, window=window, nfft=nfft, causal=causal, f_max=nyquist
    )
    band = np.searchsorted(e, res.freqs, side="right")  # bin -> band index
    energy = np.stack(
        [np.sum(res.magnitude[:, band == b] ** 2, axis=1) for b in range(e.size + 1)], axis=1
    )
    w = np.zeros_like(energy)
    w[:, 0] = 1.0  # a window without motion: the step band's
    moving = ~res.flat
    w[moving] = energy[moving] / energy[moving].sum(axis=1, keepdims=True)
    return w


# ---------------------------------------------------------------------------------------------
# N bands: the classifier's band per sample, and the N-band blend
#
# A bands table (``srm.learn.bands``) orders N estimators by the reference frequencies they serve,
# edges 0 < f_1 < ... < f_{N-1} (band b serves [f_b, f_{b+1})). The band of sample k is
#
#     mu_k = #{b >= 1 : f_b <= f^_k}                                                       (B3)
#
# of a dominant frequency f^_k: the real-time detector's (``detect_frequency`` with threshold f_1:
# 0 Hz at rest and below f_1, so band 0, the step band) or the STFT's (offline, causal). The
# N-band estimate is (B1)'s smoothed switch over mu (``multi_band_estimator``); with two bands,
# edge w_l and tau_b = 0 it is the paper's switch.


def band_schedule(
    r: np.ndarray,
    *,
    rate: float,
    edges: Sequence[float],
    classifier: str = "realtime",
    window: int = WINDOW,
    nfft: int = NFFT,
) -> np.ndarray:
    """(B3): the band index (n,) int8 of each sample of the reference r, for band ``edges``
    (Hz, increasing, > 0; empty for one band) by ``classifier`` (one of CLASSIFIERS)."""
    if classifier not in CLASSIFIERS:
        raise ValueError(f"classifier must be one of {CLASSIFIERS}, got {classifier!r}")
    e = np.asarray(edges, dtype=float)
    if e.ndim != 1 or not np.all(np.isfinite(e)) or np.any(e <= 0) or np.any(np.diff(e) <= 0):
        raise ValueError(f"edges must be increasing band boundaries > 0 Hz, got {edges!r}")
    r = np.asarray(r, dtype=float)
    if e.size == 0:
        return np.zeros(r.size, dtype=np.int8)
    if classifier == "realtime":
        f = detect_frequency(r, rate=rate, threshold=float(e[0]))
    else:
        res = stft_dominant_frequency(
            r, rate=rate, window=window, nfft=nfft, causal=classifier == "causal"
        )
        f = res.dominant
    return np.searchsorted(e, f, side="right").astype(np.int8)


def multi_band_estimator(
    estimators: Sequence[Estimator],
    reference: Reference,
    *,
    edges: Sequence[float],
    classifier: str = "realtime",
    tau: float = BLEND_TAU,
) -> BlendedEstimator:
    """N band estimators (in their table's order) blended by (B1) over (B3)'s band schedule of
    ``reference.r1``; ``tau`` (s) = 0 is the hard switch."""
    if len(estimators) != len(edges) + 1:
        raise ValueError(
            f"{len(edges) + 1} bands (edges {list(edges)}) need as many estimators, "
            f"got {len(estimators)}"
        )
    modes = band_schedule(reference.r1, rate=reference.rate, edges=edges, classifier=classifier)
    weights = smoothed_switch_weights(
        modes.astype(np.int64), n_bands=len(estimators), rate=reference.rate, tau=tau
    )
    est = BlendedEstimator(estimators, weights)
    est.name = "multi_band"
    return est


class FrequencyAwareEstimator:
    """One LSTM that reads the reference's real-time dominant frequency f_ref (Hz) beside x1, x2
    (and tau, if it takes it): the frequency-aware rival of N band networks.

    ``streaming``: a ``srm.learn.estimator.StreamingEstimator`` whose features include "f_ref";
    ``f_ref`` (n,): the schedule, one value per control sample (``from_reference``).
    """

    name = "frequency_aware"

    def __init__(self, streaming: object, f_ref: np.ndarray) -> None:
        features = getattr(streaming, "features", ())
        if "f_ref" not in features:
            raise ValueError(
                f"a frequency-aware estimator's network must read 'f_ref'; it reads {features}"
            )
        f = np.asarray(f_ref, dtype=float)
        if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f < 0):
            raise ValueError("f_ref must be a non-empty 1-D array of finite frequencies >= 0 Hz")
        self.streaming = streaming
        self.f_ref = f
        self.takes_tau = "tau" in features
        self.reset()

    @classmethod
    def from_reference(
        cls, streaming: object, reference: Reference, *, threshold: float = W_L
    ) -> FrequencyAwareEstimator:
        """f_ref = ``detect_frequency`` of ``reference.r1`` at ``threshold`` (Hz), the lowest
        band edge: the schedule the network was trained on (``frequency_feature``)."""
        return cls(
            streaming, frequency_feature(reference.r1, rate=reference.rate, threshold=threshold)
        )

    def reset(self) -> None:
        self.streaming.reset()  # type: ignore[attr-defined]
        self.k = 0

    def step(self, x1: float, x2: float, tau: float) -> float:
        """Step the network with sample k's inputs and f_ref_k; return hat z (N m)."""
        if self.k >= self.f_ref.size:
            raise IndexError(
                f"the f_ref schedule holds {self.f_ref.size} samples; sample {self.k} requested"
            )
        f = float(self.f_ref[self.k])
        self.k += 1
        step = self.streaming.step  # type: ignore[attr-defined]
        return float(step(x1, x2, tau if self.takes_tau else None, f_ref=f))


def frequency_feature(signal: np.ndarray, *, rate: float, threshold: float = W_L) -> np.ndarray:
    """The frequency-aware estimator's f_ref (Hz) of a signal that plays the reference: the
    real-time detector's frequency (``detect_frequency``), 0 at rest and below ``threshold``.
    Training computes it on the excitation command, control on the reference: the same causal
    rule on both, so the network sees at run time what it saw in training."""
    return detect_frequency(signal, rate=rate, threshold=threshold)
