"""The tracking controller: eq. 6-7 (``BaselineController``) with hat z from an ``Estimator``.

Per sample k: hat z_k from (x1_k, x2_k, tau_{k-1}), then tau_k by eq. 6 with that hat z_k.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Generic, Protocol, TypeVar, runtime_checkable

import numpy as np
from srm.control.baseline import (
    BaselineController,
    BaselineController2D,
    BaselineGains,
    DynamicsModel,
    DynamicsModel2D,
    PerAxisModel2D,
)
from srm.control.estimators import Estimator, ZeroEstimator
from srm.control.multimodal import MultiModalEstimator
from srm.control.references import Reference, Reference2D

SCHEMES = ("baseline", "low_omega", "high_omega", "multi_modal")  # the paper's four (Section V)


BaselineT = TypeVar("BaselineT", BaselineController, BaselineController2D)
EstimatorT = TypeVar("EstimatorT", Estimator, "Estimator2D")


class _Tracking(Generic[BaselineT, EstimatorT]):
    """Eq. 6-7 (``baseline``) with hat z from ``estimator``, one axis or two: what
    ``TrackingController`` and ``TrackingController2D`` share (building, ``reset``)."""

    z_hat: Any  # N m, the last hat z (0 about each axis after ``reset``)

    def __init__(self, baseline: BaselineT, estimator: EstimatorT, *, name: str = "") -> None:
        self.baseline: BaselineT = baseline
        self.estimator: EstimatorT = estimator
        self.name = name or estimator.name
        self.rate = baseline.rate
        self.reset()

    def reset(self) -> None:
        self.baseline.reset()
        self.estimator.reset()
        self.z_hat = self._no_estimate()

    @staticmethod
    def _no_estimate() -> Any:
        raise NotImplementedError


class TrackingController(_Tracking[BaselineController, Estimator]):
    """Eq. 6-7 with hat z from ``estimator`` (zero: baseline; LSTM; multi-modal; test oracle)."""

    z_hat: float

    @staticmethod
    def _no_estimate() -> float:
        return 0.0

    def step(self, x1: float, x2: float, r1: float, r2: float, r3: float, tau_prev: float) -> float:
        """tau_k (N m) from sample k's measurement, reference and the previous applied moment."""
        z = self.estimator.step(x1, x2, tau_prev)
        self.z_hat = z
        return self.baseline.step(x1, x2, r1, r2, r3, z)


def make_controller(
    scheme: str,
    model: DynamicsModel,
    *,
    gains: BaselineGains | None = None,
    rate: float = 25.0,
    estimators: Mapping[str, Estimator] | None = None,
    reference: Reference | None = None,
    classifier: str = "offline",
) -> TrackingController:
    """One of SCHEMES: "baseline", "low_omega", "high_omega" (single LSTM) or "multi_modal".

    ``estimators`` maps "low_omega"/"high_omega" to estimators; "multi_modal" also needs the
    ``reference`` to classify, and ``classifier`` (multimodal.CLASSIFIERS) says how.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
    est = dict(estimators or {})
    base = BaselineController(model, gains, rate=rate)

    def need(name: str) -> Estimator:
        if name not in est:
            raise ValueError(f"scheme {scheme!r} needs an estimator {name!r}; given {sorted(est)}")
        return est[name]

    if scheme == "baseline":
        z: Estimator = ZeroEstimator()
    elif scheme in ("low_omega", "high_omega"):
        z = need(scheme)
    else:
        if reference is None:
            raise ValueError("scheme 'multi_modal' needs the reference to classify")
        if reference.rate != rate:
            raise ValueError(f"reference rate {reference.rate} Hz != control rate {rate} Hz")
        z = MultiModalEstimator.from_reference(
            need("low_omega"), need("high_omega"), reference, classifier=classifier
        )
    return TrackingController(base, z, name=scheme)


# --- about two axes: the 2-DoF twin (srm.twin.twin.Twin2D) --------------------------------------
# SCHEMES about both axes; multi_modal switches two 2-D estimators by ONE mode for both axes (the
# hysteretic element is one vector element: classifier.classify_modes_2d, detect_modes_2d)
SCHEMES_2D = ("baseline", "low_omega", "high_omega", "multi_modal")


@runtime_checkable
class Estimator2D(Protocol):
    """One sample (x1, x2, tau_prev), each (2,) about axes (a, b), -> hat z (2,) (N m), with its
    own state; ``reset`` clears it. The 2-D ``Estimator``."""

    name: str

    def reset(self) -> None: ...

    def step(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray: ...


class ZeroEstimator2D:
    """hat z = (0, 0): the baseline scheme (paper Section V) about both axes."""

    name = "baseline"

    def reset(self) -> None:
        pass

    def step(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.zeros(2)


class PerAxisEstimator2D:
    """Two planar estimators, one per axis: hat z_i = est_i.step(x1_i, x2_i, tau_i), i = a, b
    (e.g. the planar LSTM on each axis: no coupling between the axes' hysteresis is modelled)."""

    def __init__(self, a: Estimator, b: Estimator, *, name: str = "") -> None:
        if a is b:
            raise ValueError(
                "PerAxisEstimator2D needs two estimator objects (each keeps its own state), got "
                "the same one twice"
            )
        self.a, self.b = a, b
        self.name = name or a.name

    def reset(self) -> None:
        self.a.reset()
        self.b.reset()

    def step(self, x1: np.ndarray, x2: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.array(
            [
                self.a.step(float(x1[0]), float(x2[0]), float(tau[0])),
                self.b.step(float(x1[1]), float(x2[1]), float(tau[1])),
            ]
        )


class TrackingController2D(_Tracking[BaselineController2D, Estimator2D]):
    """Eq. 6-7 about both axes (``BaselineController2D``) with hat z (2,) from an
    ``Estimator2D``. Per sample k: hat z_k from (x1_k, x2_k, tau_{k-1}), then tau_k (2,)."""

    z_hat: np.ndarray

    @staticmethod
    def _no_estimate() -> np.ndarray:
        return np.zeros(2)

    def step(
        self,
        x1: np.ndarray,
        x2: np.ndarray,
        r1: np.ndarray,
        r2: np.ndarray,
        r3: np.ndarray,
        tau_prev: np.ndarray,
    ) -> np.ndarray:
        """tau_k (2,) (N m) from sample k's measurement, reference and the previous applied
        moments."""
        z = np.asarray(self.estimator.step(x1, x2, tau_prev), dtype=float)
        if z.shape != (2,):
            raise ValueError(f"{self.estimator.name}: hat z must be (2,), got shape {z.shape}")
        self.z_hat = z
        return self.baseline.step(x1, x2, r1, r2, r3, z)


def make_controller_2d(
    scheme: str,
    model: DynamicsModel2D | PerAxisModel2D,
    *,
    gains: BaselineGains | tuple[BaselineGains, BaselineGains] | None = None,
    rate: float = 25.0,
    estimators: Mapping[str, Estimator2D] | None = None,
    reference: Reference2D | None = None,
    classifier: str = "offline",
) -> TrackingController2D:
    """One of SCHEMES_2D about both axes: "baseline" (hat z = 0), "low_omega"/"high_omega" with
    that 2-D estimator from ``estimators`` (e.g. a ``PerAxisEstimator2D``), or "multi_modal":
    both switched by one mode for both axes, from the 2-D ``reference`` by ``classifier``
    (multimodal.CLASSIFIERS), as ``make_controller`` in the plane."""
    if scheme not in SCHEMES_2D:
        raise ValueError(f"scheme must be one of {SCHEMES_2D} (2-D), got {scheme!r}")
    base = BaselineController2D(model, gains, rate=rate)
    if scheme == "baseline":
        return TrackingController2D(base, ZeroEstimator2D(), name=scheme)
    est = dict(estimators or {})

    def need(name: str) -> Estimator2D:
        if name not in est:
            raise ValueError(f"scheme {scheme!r} needs an estimator {name!r}; given {sorted(est)}")
        return est[name]

    if scheme != "multi_modal":
        return TrackingController2D(base, need(scheme), name=scheme)
    if reference is None:
        raise ValueError("scheme 'multi_modal' needs the reference to classify (a Reference2D)")
    if not isinstance(reference, Reference2D):
        raise ValueError(
            f"scheme 'multi_modal' about two axes classifies a Reference2D, got "
            f"{type(reference).__name__} (lift a planar one: references.lift_reference)"
        )
    if reference.rate != rate:
        raise ValueError(f"reference rate {reference.rate} Hz != control rate {rate} Hz")
    z = MultiModalEstimator.from_reference(
        need("low_omega"), need("high_omega"), reference, classifier=classifier
    )
    return TrackingController2D(base, z, name=scheme)
