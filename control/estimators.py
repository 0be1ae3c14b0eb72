"""Sources of hat z for eq. 6b: none (baseline), a streaming LSTM (low/high-omega), a test oracle.

Every estimator is stepped exactly once per control sample with what a lab has at sample k: the
measured x1_k (rad), x2_k (rad/s) and the actuation moment applied over the previous period,
tau_{k-1} (N m; 0 at k = 0). The multi-modal switch (control.multimodal) is an estimator too.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Estimator(Protocol):
    """One sample (x1, x2, tau_prev) -> hat z (N m), with its own state; ``reset`` clears it."""

    name: str

    def reset(self) -> None: ...

    def step(self, x1: float, x2: float, tau: float) -> float: ...


class ZeroEstimator:
    """hat z = 0: the baseline scheme (paper Section V)."""

    name = "baseline"

    def reset(self) -> None:
        pass

    def step(self, x1: float, x2: float, tau: float) -> float:
        return 0.0


def _takes_tau(step: Callable[..., float]) -> bool:
    try:
        params = list(inspect.signature(step).parameters.values())
    except (TypeError, ValueError):
        return True
    positional = [
        p
        for p in params
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_POSITIONAL)
    ]
    return len(positional) >= 3 or any(p.kind == p.VAR_POSITIONAL for p in positional)


class LearnedEstimator:
    """hat z from a streaming LSTM (learn.estimator: ``.reset()``, ``.step(x1, x2[, tau])``).

    tau is passed when the network takes it: from its ``features`` if it declares them, else from
    the arity of its ``step``.
    """

    def __init__(self, streaming: Any, *, name: str = "lstm") -> None:
        for attr in ("reset", "step"):
            if not callable(getattr(streaming, attr, None)):
                raise TypeError(
                    f"streaming estimator must have a callable .{attr}(), got {type(streaming)}"
                )
        self.streaming = streaming
        self.name = name
        features = getattr(streaming, "features", None)
        self.takes_tau = "tau" in features if features is not None else _takes_tau(streaming.step)
        self._step = streaming.step

    @classmethod
    def from_checkpoint(cls, path: str | Path, *, name: str | None = None) -> LearnedEstimator:
        """Load a learn.estimator checkpoint as its plain-numpy streaming form."""
        from srm.learn.estimator import StreamingEstimator

        return cls(StreamingEstimator.from_checkpoint(path), name=name or Path(path).stem)

    def reset(self) -> None:
        self.streaming.reset()

    def step(self, x1: float, x2: float, tau: float) -> float:
        if self.takes_tau:
            return float(self._step(x1, x2, tau))
        return float(self._step(x1, x2))


class LearnedEstimator2D(LearnedEstimator):
    """hat z (2,) from a streaming 2-D LSTM (learn.estimator ``StreamingEstimator2D``: x1, x2 and
    tau each (2,)): the ``Estimator2D`` of ``srm.control.controller``. tau is passed when the
    network reads it ("tau_a" or "tau_b" among its ``features``)."""

    def __init__(self, streaming: Any, *, name: str = "lstm") -> None:
        super().__init__(streaming, name=name)
        features = getattr(streaming, "features", None)
        if features is not None:
            self.takes_tau = any(f in ("tau_a", "tau_b") for f in features)

    @classmethod
    def from_checkpoint(cls, path: str | Path, *, name: str | None = None) -> LearnedEstimator2D:
        """Load a learn.estimator 2-D checkpoint as its plain-numpy streaming form."""
        from srm.learn.estimator import StreamingEstimator2D

        return cls(StreamingEstimator2D.from_checkpoint(path), name=name or Path(path).stem)

    def step(self, x1: Any, x2: Any, tau: Any) -> Any:
        out = self._step(x1, x2, tau) if self.takes_tau else self._step(x1, x2)
        return np.asarray(out, dtype=float)


class OracleEstimator:
    """TEST ONLY: hat z = the true z from ``source()`` (e.g. the twin's z_true); never in tables.

    It breaks the rule that control sees only measurements, which is why it exists: it realises
    Theorem 1's "perfect model knowledge" case.
    """

    name = "oracle"

    def __init__(self, source: Callable[[], float]) -> None:
        if not callable(source):
            raise TypeError(f"source must be callable, got {type(source)}")
        self.source = source

    def reset(self) -> None:
        pass

    def step(self, x1: float, x2: float, tau: float) -> float:
        return float(self.source())


def oracle_for(plant: object) -> OracleEstimator:
    """TEST ONLY: an oracle hat z reading the plant's true z, ``plant.truth()[1]``, each sample."""
    return OracleEstimator(lambda: plant.truth()[1])  # type: ignore[attr-defined]
