"""The free-decay experiment of paper II.C.1 on the twin as a black box.

A pressure pulse knocks the tip (or a release from a deflected rest), sized so that the swing is
moderate (``DecayConfig.target_amplitude``: a large swing brings in the hysteresis and the
stiffening, a small one sinks in the noise); the free decay is recorded at a high sensor rate (the
25 Hz EM sensor gives five samples per period of the first bending mode, about 5 Hz on the default
rod) until its oscillation has sunk into the sensor noise, so the record length follows the rod's
own frequency and damping.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from srm.sysid.signals import (
    BlackBox,
    IdentificationError,
    SettleCriterion,
    dominant_frequency,
    estimate_noise,
    floor_reached,
    hold_until_settled,
    noise_at_rest,
    oscillation_amplitude,
)
from srm.twin.params import SRMParams


@dataclass(frozen=True)
class DecayConfig:
    """The free-decay experiment of paper II.C.1 ("manually exciting the manipulator").

    From reset the command is 0 until the sensor noise estimate settles (``noise_at_rest``, which
    waits out the sag under gravity). Then a short pressure pulse of ``pulse_command`` for
    ``pulse_duration`` knocks the tip, the command returns to 0 and x1 is recorded. With
    ``pulse_duration = None`` it is instead a release from a deflected rest: ``pulse_command`` is
    held until x1 settles, then steps to 0.

    The knock is sized, as a lab would, to a moderate swing: the peak |x1 - rest| of the record
    should lie within a factor ``amplitude_tolerance`` of ``target_amplitude``. Otherwise, once
    the tip is back at rest, the pulse is repeated with its command scaled by target / peak
    (|command| <= ``max_command``; beyond that the pulse lengthens, up to half the measured
    period), at most ``max_pulses`` knocks in all; the record closest to the target is kept. A
    large swing brings in the hysteresis and the hyperelastic stiffening and a tiny one sinks in
    the noise; ``target_amplitude = None`` keeps the given pulse.

    The record length follows the decay (``record_time = None``): x1 is recorded until the
    oscillation has sunk into the sensor noise (``floor_reached``: amplitude estimate over the
    last ``floor_periods`` measured periods below ``floor_ratio`` x the noise std, twice in a
    row), then for a tail of ``tail_fraction`` of the whole record at that floor (the envelope
    fit reads its noise floor there), at most ``max_record_time``. A number for ``record_time``
    records that fixed length instead.

    The record is taken at ``sensor_rate`` (a high-speed recording: the first bending mode,
    about 5 Hz on the default rod, needs many samples per period, and the 25 Hz EM sensor gives
    five), rounded to the nearest rate that divides the physics timestep into whole substeps.
    """

    pulse_command: float = 0.5  # bar, the first knock (then scaled to target_amplitude)
    pulse_duration: float | None = 0.04  # s; None: release from a deflected rest
    target_amplitude: float | None = 0.35  # rad, peak swing sought; None: the pulse as given
    amplitude_tolerance: float = 1.5  # -, peak accepted within target / tol .. target x tol
    max_pulses: int = 4  # knocks at most
    max_command: float = 2.0  # bar, |command| of a scaled knock (paper eq. 3-4 range)
    record_time: float | None = None  # s; None: until the noise floor plus a tail (see above)
    max_record_time: float = 30.0  # s, one decay record (and one wait for rest) at most
    floor_ratio: float = 1.0  # -, oscillation amplitude / noise std that counts as at rest
    floor_periods: float = 3.0  # periods of the measured oscillation in the at-rest window
    tail_fraction: float = 0.25  # -, fraction of the record recorded after the floor is reached
    sensor_rate: float = 500.0  # Hz
    settle_samples: int = 50  # samples in the spread window at sensor_rate (release only)
    settle_factor: float = 6.0  # tolerance / noise std (release only)
    max_hold: float = 10.0  # s (release only)
    noise_samples: int = 250  # samples per block of the noise estimate at rest
    floor_factor: float = 5.0  # the fit stops where the envelope falls below this x its floor

    def __post_init__(self) -> None:
        for name in (
            "sensor_rate",
            "max_hold",
            "settle_factor",
            "floor_factor",
            "max_record_time",
            "floor_ratio",
            "floor_periods",
            "max_command",
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"DecayConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.record_time is not None and not self.record_time > 0:
            raise ValueError(
                f"DecayConfig.record_time must be > 0 s or None, got {self.record_time}"
            )
        if self.pulse_command == 0:
            raise ValueError("DecayConfig.pulse_command must be non-zero bar, got 0")
        if abs(self.pulse_command) > self.max_command:
            raise ValueError(
                f"DecayConfig.pulse_command must be within +-max_command = {self.max_command} "
                f"bar, got {self.pulse_command}"
            )
        if self.pulse_duration is not None and not self.pulse_duration > 0:
            raise ValueError(
                f"DecayConfig.pulse_duration must be > 0 s or None, got {self.pulse_duration}"
            )
        if self.target_amplitude is not None and not self.target_amplitude > 0:
            raise ValueError(
                f"DecayConfig.target_amplitude must be > 0 rad or None, got {self.target_amplitude}"
            )
        if not self.amplitude_tolerance > 1:
            raise ValueError(
                f"DecayConfig.amplitude_tolerance must be > 1, got {self.amplitude_tolerance}"
            )
        if self.max_pulses < 1:
            raise ValueError(f"DecayConfig.max_pulses must be >= 1, got {self.max_pulses}")
        if not 0 < self.tail_fraction < 0.5:
            raise ValueError(
                f"DecayConfig.tail_fraction must be in (0, 0.5), got {self.tail_fraction}"
            )


def recording_params(params: SRMParams, sensor_rate: float) -> SRMParams:
    """The parameters with the sensor at the rate nearest ``sensor_rate`` (Hz) that divides the
    physics timestep into whole substeps (the high-speed recording of the free decay)."""
    if not sensor_rate > 0:
        raise ValueError(f"sensor_rate must be > 0 Hz, got {sensor_rate}")
    h = params.simulation.timestep
    substeps = max(1, round(1.0 / (h * sensor_rate)))
    rate = 1.0 / (h * substeps)
    cutoff = min(params.sensor.velocity_cutoff, 0.45 * rate)
    return params.replace(sensor={"rate": rate, "velocity_cutoff": cutoff})


@dataclass(frozen=True)
class FreeDecay:
    """One recorded free decay and the knock that started it (``record_free_decay``)."""

    t: np.ndarray = field(repr=False)  # (n,) s, from the end of the excitation
    x1: np.ndarray = field(repr=False)  # (n,) rad
    command: float  # bar, of the knock (or the released hold)
    duration: float | None  # s, of the knock; None for a release
    peak: float  # rad, max |x1 - rest| of the record, rest = the mean of its tail
    attempts: int  # knocks made (the kept record is one of them)
    noise: float  # rad, sensor noise std measured at rest before the first knock
    sample_rate: float  # Hz

    def to_dict(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "duration": self.duration,
            "peak": self.peak,
            "attempts": self.attempts,
            "noise": self.noise,
            "record_time": float(self.t[-1]) if self.t.size else 0.0,
            "sample_rate": self.sample_rate,
        }


def _record_until_floor(
    measure: Callable[[float], float], noise: float, rate: float, config: DecayConfig, what: str
) -> np.ndarray:
    """x1 at command 0 until ``floor_reached`` twice in a row, then the tail; (n,) rad."""
    max_n = round(config.max_record_time * rate)
    check = max(1, round(0.1 * rate))  # samples between checks (0.1 s)
    xs: list[float] = []
    hits = 0
    while len(xs) < max_n:
        step = min(max(check, len(xs) // 20), max_n - len(xs))
        xs.extend(measure(0.0) for _ in range(step))
        rec = np.asarray(xs)
        if floor_reached(rec, rate, noise, ratio=config.floor_ratio, periods=config.floor_periods):
            hits += 1
            if hits == 2:
                n_tail = math.ceil(len(xs) * config.tail_fraction / (1.0 - config.tail_fraction))
                xs.extend(measure(0.0) for _ in range(n_tail))
                return np.asarray(xs)
        else:
            hits = 0
    rec = np.asarray(xs)
    tail = rec[-max(round(0.5 * rate), 3) :]
    raise IdentificationError(
        f"{what}: the free decay did not sink into the sensor noise within "
        f"DecayConfig.max_record_time = {config.max_record_time} s (oscillation amplitude "
        f"{oscillation_amplitude(tail, noise):.3g} rad over the last 0.5 s, noise std "
        f"{noise:.3g} rad, floor_ratio {config.floor_ratio}); raise max_record_time"
    )


def record_free_decay(
    twin: BlackBox, *, sample_rate: float, config: DecayConfig | None = None
) -> FreeDecay:
    """The free decay of ``DecayConfig``: knocks sized to the target swing, each recorded to rest.

    ``sample_rate`` (Hz) is the rate of ``twin.step``.
    """
    config = config or DecayConfig()
    if not sample_rate > 0:
        raise ValueError(f"sample_rate must be > 0 Hz, got {sample_rate}")
    rate = float(sample_rate)

    def measure(command: float) -> float:
        return float(twin.step(command).x1)

    twin.reset()
    noise = noise_at_rest(measure, samples=config.noise_samples)
    # The sag from the straight reset rings at the mode the knock excites: wait it out, then take
    # the noise from the quiet tail (the first estimate may still hold some of the ringing).
    quiet = _record_until_floor(measure, noise, rate, config, "waiting for rest after reset")
    noise = estimate_noise(quiet[-max(round(config.tail_fraction * quiet.size), 3) :])
    command, duration = float(config.pulse_command), config.pulse_duration
    kept: tuple[float, FreeDecay] | None = None
    for attempt in range(1, config.max_pulses + 1):
        if duration is None:
            crit = SettleCriterion(
                samples=config.settle_samples,
                tolerance=max(config.settle_factor * noise, 1e-6),
                max_hold=max(math.ceil(config.max_hold * rate), config.settle_samples),
            )
            hold_until_settled(measure, command, crit)
        else:
            for _ in range(max(1, round(duration * rate))):
                measure(command)
        what = f"knock {attempt} ({command:+.3g} bar)"
        if config.record_time is None:
            x1 = _record_until_floor(measure, noise, rate, config, what)
        else:
            x1 = np.array([measure(0.0) for _ in range(round(config.record_time * rate))])
        n_tail = max(round(config.tail_fraction * x1.size), 1)
        peak = float(np.max(np.abs(x1 - x1[-n_tail:].mean()))) if x1.size else 0.0
        rec = FreeDecay(
            t=np.arange(1, x1.size + 1) / rate,
            x1=x1,
            command=command,
            duration=duration,
            peak=peak,
            attempts=attempt,
            noise=noise,
            sample_rate=rate,
        )
        target = config.target_amplitude
        if target is None or not peak > 0:
            return rec
        miss = abs(math.log(peak / target))
        if kept is None or miss < kept[0]:
            kept = (miss, rec)
        if miss <= math.log(config.amplitude_tolerance) or attempt == config.max_pulses:
            break
        # Resize the knock: the swing of a short pulse grows with its impulse (command x time);
        # at the command limit the pulse lengthens instead, up to half the measured period.
        want = command * target / peak
        new_command = max(-config.max_command, min(config.max_command, want))
        new_duration = duration
        if duration is not None and abs(want) > config.max_command:
            half_period = 0.5 / dominant_frequency(x1, rate) if x1.size >= 64 else duration
            new_duration = max(
                duration, min(duration * abs(want) / config.max_command, half_period)
            )
        if new_command == command and new_duration == duration:
            break  # the largest knock allowed, and still short of the target
        command, duration = new_command, new_duration
        if config.record_time is not None:  # a fixed record may end before rest: wait it out
            _record_until_floor(measure, noise, rate, config, f"waiting for rest after {what}")
    assert kept is not None
    return replace(kept[1], attempts=attempt)
