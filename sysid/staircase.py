"""The quasi-static staircase of paper II.C.2 / Fig. 2: one protocol, on one twin or on a batch.

The command visits set points (bar) in turn: up the ascending branch, back down the descending
one. Between set points it ramps at ``SweepProtocol.ramp_rate`` (or jumps), then holds each, for a
fixed time or until the measured x1 settles; the set point's x1 (rad) is the mean of the end of
the hold. ``run_staircase`` plays it on anything that steps commands to measured x1, one
simulation or many in lockstep: ``static_sweep`` (identification, one twin, holds until settled)
and ``srm.sysid.calibration.simulate_static_map`` (a BatchTwin of candidates, replaying a lab's
holds) are this one protocol.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from srm.sysid.signals import BlackBox, SettleCriterion, noise_at_rest, settle
from srm.sysid.static_map import RestorativeFit, RestorativeMap


@dataclass(frozen=True)
class SweepProtocol:
    """The staircase played on the twin (paper II.C.2): ramp to each set point, hold.

    From the reset (after ``rest`` s at 0 bar) the command moves to every set point in turn
    along a ramp of ``ramp_rate`` (one small step per sensor period, standing in for the paper's
    5 mbar steps; ``inf`` jumps), then holds it (``hold``, or the map's own per-point holds, plus
    ``lead_in`` at the first point); x1 is the mean of the last ``average`` samples of the hold.
    With ``settle`` every hold instead lasts until x1 settles (``SettleCriterion``, whose window
    gives the mean), and the lead-in is one such settling at the first set point.

    The loop depends on this protocol, so the fit replays the lab's exactly. The rod rings (first
    bending mode 5.4 Hz, damping ratio 0.09 on the default twin) and the hysteretic element
    remembers every small reversal of a joint, so the ramp rate and which set points are visited
    leave their imprint: halving the ramp rate or skipping every other set point moved the default
    twin's loop by about 2e-3 rad RMS (doubling the hold, by 3e-4 rad). The default, 0.2 bar/s
    ramps and 1 s holds averaged whole, keeps a candidate sweep of the sample's 81 set points near
    130 s of simulated time. The rod still moves during a hold (about 1.7e-3 rad peak to peak,
    mostly the end of the approach), but the mean of its last 0.2 s differs from the whole hold's
    by < 1e-4 rad: settled within the sensor's noise, and replayed identically for every candidate.
    """

    ramp_rate: float = 0.2  # bar/s between set points (and from rest to the first one); inf: jumps
    hold: float = 1.0  # s at each set point (where the map records no holds of its own)
    average: int = 25  # samples at the end of each hold (all of a 1 s hold at 25 Hz)
    rest: float = 0.0  # s at 0 bar after the reset, before the sweep
    lead_in: float = 0.0  # s at the first set point before its recorded hold
    settle: SettleCriterion | None = None  # hold each set point until settled instead

    def __post_init__(self) -> None:
        if not self.ramp_rate > 0 or not self.hold > 0:
            raise ValueError(
                "SweepProtocol.ramp_rate must be > 0 bar/s and hold > 0 s, got "
                f"{self.ramp_rate} and {self.hold}"
            )
        if not self.rest >= 0 or not self.lead_in >= 0:
            raise ValueError(
                f"SweepProtocol.rest and lead_in must be >= 0 s, got {self.rest} and {self.lead_in}"
            )
        if self.average < 1:
            raise ValueError(f"SweepProtocol.average must be >= 1 sample, got {self.average}")

    def hold_samples(self, rate: float) -> int:
        """Samples per hold at a sensor rate (Hz); at least ``average``."""
        return max(round(self.hold * rate), self.average)

    def ramp_samples(self, delta: float, rate: float) -> int:
        """Samples of the ramp over a command change of ``delta`` (bar) at a sensor rate (Hz)."""
        return max(math.ceil(abs(delta) * rate / self.ramp_rate - 1e-9), 1)


def run_staircase(
    measure: Callable[[np.ndarray], np.ndarray],
    commands: np.ndarray,
    protocol: SweepProtocol,
    *,
    rate: float,
    timing: np.ndarray | None = None,
    holds: np.ndarray | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Play ``protocol`` over the set points ``commands`` (n, nsim) bar from a reset simulation.

    ``measure(u)`` applies the commands u (nsim,) bar for one sensor period (``rate`` Hz) and
    returns the measured x1 (nsim,) rad. The ramps are timed by ``timing`` (n,) bar (default the
    first simulation's commands), so that simulations of different gains share one timeline;
    ``holds`` (n,) are the samples held at each set point (default ``protocol.hold_samples``;
    unused with ``protocol.settle``). ``progress(1)`` is called after each hold.

    Returns the x1 of every set point (nsim, n) rad and the samples held there (n,).
    """
    commands = np.asarray(commands, dtype=float)
    n, nsim = commands.shape
    timing = commands[:, 0] if timing is None else np.asarray(timing, dtype=float)
    if holds is None:
        holds = np.full(n, protocol.hold_samples(rate))
    zero = np.zeros(nsim)
    for _ in range(round(protocol.rest * rate)):
        measure(zero)
    out = np.empty((nsim, n))
    held = np.empty(n, dtype=int)
    previous = zero
    for i, target in enumerate(commands):
        delta = target - previous
        n_ramp = protocol.ramp_samples(float(timing[i] - (timing[i - 1] if i else 0.0)), rate)
        for k in range(1, n_ramp):
            measure(previous + delta * (k / n_ramp))
        if protocol.settle is not None:
            if i == 0:
                settle(measure, target, protocol.settle)  # reach the start of the loop
            out[:, i], held[i] = settle(measure, target, protocol.settle)
        else:
            if i == 0:
                for _ in range(round(protocol.lead_in * rate)):
                    measure(target)
            n_hold = int(holds[i])
            n_avg = min(protocol.average, n_hold)
            acc = np.zeros(nsim)
            for k in range(n_hold):
                x1 = measure(target)
                if k >= n_hold - n_avg:
                    acc += x1
            out[:, i] = acc / n_avg
            held[i] = n_hold
        if progress is not None:
            progress(1)
        previous = target
    return out, held


# ---------------------------------------------------------------------------------------------
# The identification's loop on one twin
# ---------------------------------------------------------------------------------------------


QUICK_STEP = 0.05  # bar; the quick sweep (``srm identify --quick``): 50 mbar steps, not 5


@dataclass(frozen=True)
class SweepConfig:
    """The quasi-static loop of paper II.C.2 / Fig. 2.

    From reset the command goes to ``command_min`` and settles there (which also wipes the
    hysteretic memory of the start), then steps by ``step`` up to ``command_max`` (the ascending
    branch) and back down to ``command_min`` (the descending branch), each value held until the
    measured x1 settles (``SettleCriterion`` with tolerance ``settle_factor`` x the sensor noise
    std measured over ``noise_samples`` at the start, unless ``tolerance`` is given).
    """

    step: float = 0.005  # bar (5 mbar, paper II.C.2)
    command_min: float = -2.0  # bar
    command_max: float = 2.0  # bar
    settle_samples: int = 10  # samples in the spread window
    settle_skip: int = 3  # samples after each step kept out of the window (2.4 regulator lags)
    settle_factor: float = 5.0  # tolerance / noise std
    tolerance: float | None = None  # rad, peak-to-peak; None: settle_factor x measured noise
    min_tolerance: float = 1e-5  # rad; floor for a noise-free sensor
    max_hold: float = 10.0  # s per command
    noise_samples: int = 50  # samples per block of the noise estimate at rest (noise_at_rest)

    def __post_init__(self) -> None:
        if not self.step > 0:
            raise ValueError(f"SweepConfig.step must be > 0 bar, got {self.step}")
        if not self.command_max > self.command_min:
            raise ValueError(
                f"SweepConfig.command_max must be > command_min, got {self.command_max} <= "
                f"{self.command_min}"
            )
        if self.step > self.command_max - self.command_min:
            raise ValueError(
                f"SweepConfig.step must be <= the command span "
                f"{self.command_max - self.command_min} bar, got {self.step}"
            )
        if self.tolerance is not None and not self.tolerance >= 0:
            raise ValueError(f"SweepConfig.tolerance must be >= 0 rad, got {self.tolerance}")
        if not self.settle_factor > 0:
            raise ValueError(f"SweepConfig.settle_factor must be > 0, got {self.settle_factor}")
        if self.settle_skip < 0:
            raise ValueError(f"SweepConfig.settle_skip must be >= 0, got {self.settle_skip}")
        if self.settle_samples < 2 or self.noise_samples < 3:
            raise ValueError(
                "SweepConfig.settle_samples must be >= 2 and noise_samples >= 3, got "
                f"{self.settle_samples} and {self.noise_samples}"
            )
        if not self.max_hold > 0:
            raise ValueError(f"SweepConfig.max_hold must be > 0 s, got {self.max_hold}")

    def commands(self) -> np.ndarray:
        """The ascending command grid (bar), both ends included."""
        n = math.floor((self.command_max - self.command_min) / self.step + 1e-9)
        grid = self.command_min + self.step * np.arange(n + 1)
        if grid[-1] < self.command_max - 1e-12:
            grid = np.append(grid, self.command_max)
        return grid

    def protocol(self, tolerance: float, sample_rate: float) -> SweepProtocol:
        """The staircase of ``static_sweep``: jumps, each set point held until settled."""
        max_hold = max(
            math.ceil(self.max_hold * sample_rate), self.settle_samples + self.settle_skip
        )
        crit = SettleCriterion(
            samples=self.settle_samples, tolerance=tolerance, max_hold=max_hold,
            skip=self.settle_skip,
        )  # fmt: skip
        return SweepProtocol(ramp_rate=math.inf, average=self.settle_samples, settle=crit)

    @staticmethod
    def replay(
        sweep: dict[str, Any],
        *,
        rate: float,
        holds: np.ndarray,
        rest_samples: int | None = None,
        lead_in_samples: int | None = None,
    ) -> SweepProtocol:
        """The protocol that replays a recorded ``static_sweep`` (its ``SweepConfig`` as a dict,
        its holds in samples per point, ``rate`` Hz) with fixed holds.

        It jumps from set point to set point and holds each (the median recorded hold); x1 is the
        mean of the last ``settle_samples``. Before the loop it rests at 0 bar for its noise
        estimate and settles at the first set point, for the recorded ``rest_samples`` and
        ``lead_in_samples``; a record without them (an older file) is replayed with two blocks
        of ``noise_samples`` at rest and a 3 s lead-in. A rod with slow creep (the Maxwell
        branches) remembers that difference, an elastic one forgets it.
        """
        rest = 2 * int(sweep.get("noise_samples", 50)) if rest_samples is None else rest_samples
        return SweepProtocol(
            ramp_rate=math.inf,
            hold=float(np.median(holds)) / rate,
            average=int(sweep.get("settle_samples", 10)),
            rest=rest / rate,
            lead_in=3.0 if lead_in_samples is None else lead_in_samples / rate,
        )


@dataclass(frozen=True)
class SweepResult:
    """The identified loop: both branches on one command grid (ascending order), paper Fig. 2."""

    command: np.ndarray  # (n,) bar
    tau: np.ndarray  # (n,) N m, gamma x command
    x1_ascending: np.ndarray  # (n,) rad, settled x1 on the way up
    x1_descending: np.ndarray  # (n,) rad, settled x1 on the way down
    hold_ascending: np.ndarray  # (n,) samples held
    hold_descending: np.ndarray  # (n,) samples held
    noise: float  # rad, sensor noise std measured at rest
    tolerance: float  # rad, settling tolerance used
    sample_rate: float  # Hz
    rest_samples: int = 0  # samples at 0 bar before the loop (the noise estimate)
    lead_in_samples: int = 0  # samples settling at the first set point before its hold

    @property
    def x1_mean(self) -> np.ndarray:
        """The mean of the two branches at each moment (the hysteresis-free static map)."""
        return 0.5 * (self.x1_ascending + self.x1_descending)

    @property
    def branch_gap(self) -> np.ndarray:
        """x1 descending - ascending (rad) at each moment."""
        return self.x1_descending - self.x1_ascending

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command.tolist(),
            "tau": self.tau.tolist(),
            "x1_ascending": self.x1_ascending.tolist(),
            "x1_descending": self.x1_descending.tolist(),
            "x1_mean": self.x1_mean.tolist(),
            "hold_ascending": self.hold_ascending.tolist(),
            "hold_descending": self.hold_descending.tolist(),
            "noise": self.noise,
            "tolerance": self.tolerance,
            "sample_rate": self.sample_rate,
            "rest_samples": self.rest_samples,
            "lead_in_samples": self.lead_in_samples,
        }


def static_sweep(
    twin: BlackBox,
    *,
    sample_rate: float,
    config: SweepConfig | None = SweepConfig(),
    progress: Callable[[int], None] | None = None,
) -> SweepResult:
    """Paper II.C.2: the settled x1 (rad) over an ascending then descending command staircase.

    ``sample_rate`` (Hz) is the rate of ``twin.step``; ``progress(n)`` is called after each hold.
    """
    config = config or SweepConfig()
    if not sample_rate > 0:
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate}")
    grid = config.commands()

    calls = [0]  # samples measured so far, to record the rest and the lead-in for a replay
    first_hold_end: list[int] = []

    def measure(command: float) -> float:
        calls[0] += 1
        return float(twin.step(command).x1)

    def on_hold(n: int) -> None:
        if not first_hold_end:
            first_hold_end.append(calls[0])
        if progress is not None:
            progress(n)

    twin.reset()
    noise = noise_at_rest(measure, samples=config.noise_samples)
    rest_samples = calls[0]
    tol = (
        config.tolerance
        if config.tolerance is not None
        else max(config.settle_factor * noise, config.min_tolerance)
    )
    n = grid.size
    # Up the grid, then down from the one below the top: the top of the loop is shared.
    x1, held = run_staircase(
        lambda u: np.array([measure(float(u[0]))]),
        np.r_[grid, grid[-2::-1]][:, None],
        config.protocol(tol, sample_rate),
        rate=sample_rate,
        progress=on_hold,
    )
    # The protocol jumps (no ramp samples): what came before the first hold's end is the rest,
    # the lead-in settling and the first hold.
    lead_in = first_hold_end[0] - rest_samples - int(held[0])
    x_dn = np.r_[x1[0, n:][::-1], x1[0, n - 1]]
    n_dn = np.r_[held[n:][::-1], 0]
    return SweepResult(
        command=grid,
        tau=twin.gamma * grid,
        x1_ascending=x1[0, :n],
        x1_descending=x_dn,
        hold_ascending=held[:n],
        hold_descending=n_dn,
        noise=noise,
        tolerance=tol,
        sample_rate=sample_rate,
        rest_samples=rest_samples,
        lead_in_samples=lead_in,
    )


def fit_loop(sweep: SweepResult) -> RestorativeFit:
    """Eq. 2 fitted to the mean of the two branches: x1_mean(tau) on the grid, then tau = R(x1)."""
    return RestorativeMap.fit(sweep.x1_mean, sweep.tau)
