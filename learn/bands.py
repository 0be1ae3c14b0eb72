"""The estimators' frequency bands (paper III.B, IV.B): which excitation trains each, and which
reference frequencies each serves; read from a bands table (``models/bands.toml``: the paper's two).

A band is trained as the paper trains its two: open-loop runs of the twin under its excitation
(eq. 3 steps or eq. 4 sines over ``freq_range``), eq. 5 targets, one Table I LSTM. Band i serves
the reference's dominant frequencies in [serves_from_i, serves_from_{i+1}), the first from 0 Hz:
``band_of`` is that lookup, and a two-band table with serves_from = (0, w_l) is the paper's switch.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from srm.learn.excitation import sine_excitation, step_excitation
from srm.twin.atomic import FileCheck

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
PAPER_BANDS_PATH = MODELS_DIR / "bands.toml"  # the paper's low- and high-omega bands
EXCITATION_KINDS = ("step", "sine")
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789_")
_REMEDY = "see models/bands.toml for the format"


def is_band_name(name: object) -> bool:
    """A band name is a file stem: lower-case letters, digits and "_", not first a digit."""
    return (
        isinstance(name, str) and bool(name) and set(name) <= _NAME_CHARS and not name[0].isdigit()
    )


@dataclass(frozen=True)
class Band:
    """One estimator's band: its excitation and the reference frequencies it serves."""

    name: str  # a file stem: lower-case letters, digits, "_" (estimators/<name>.pt)
    excitation: str  # "step" (eq. 3) or "sine" (eq. 4)
    serves_from: float  # Hz, the lowest dominant reference frequency this band is used for
    amplitude: float = 2.0  # bar, eq. 3's A0 / eq. 4's A1 ~ U[-amplitude, amplitude]
    freq_range: tuple[float, float] | None = None  # Hz, eq. 4's w ~ U[lo, hi] (sines only)
    p_update: float = 0.05  # eq. 3's redraw probability per sample after the dwell (steps only)
    dwell: float = 3.0  # s, eq. 3's minimum hold (steps only)
    index: int = 0  # position in its table, mixed into the data seeds (bands draw independently)

    def __post_init__(self) -> None:
        if not is_band_name(self.name):
            raise ValueError(
                f"Band.name must be lower-case letters, digits and '_' (not first a digit), "
                f"got {self.name!r}"
            )
        if self.excitation not in EXCITATION_KINDS:
            raise ValueError(
                f"Band.excitation of {self.name!r} must be one of {EXCITATION_KINDS}, "
                f"got {self.excitation!r}"
            )
        if not (math.isfinite(self.serves_from) and self.serves_from >= 0):
            raise ValueError(
                f"Band.serves_from of {self.name!r} must be >= 0 Hz, got {self.serves_from!r}"
            )
        if not (math.isfinite(self.amplitude) and self.amplitude > 0):
            raise ValueError(
                f"Band.amplitude of {self.name!r} must be > 0 bar, got {self.amplitude!r}"
            )
        if self.excitation == "sine":
            fr = self.freq_range
            if fr is None or len(fr) != 2 or not (0 < fr[0] <= fr[1] < math.inf):
                raise ValueError(
                    f"Band.freq_range of sine band {self.name!r} must be [lo, hi] Hz with "
                    f"0 < lo <= hi, got {fr!r}"
                )
            object.__setattr__(self, "freq_range", (float(fr[0]), float(fr[1])))
        elif self.freq_range is not None:
            raise ValueError(f"Band.freq_range is for sine bands; step band {self.name!r} has one")
        if not 0.0 < self.p_update <= 1.0:
            raise ValueError(
                f"Band.p_update of {self.name!r} must be in (0, 1], got {self.p_update!r}"
            )
        if not (math.isfinite(self.dwell) and self.dwell >= 0):
            raise ValueError(f"Band.dwell of {self.name!r} must be >= 0 s, got {self.dwell!r}")
        if not (isinstance(self.index, int) and self.index >= 0):
            raise ValueError(f"Band.index must be an integer >= 0, got {self.index!r}")

    def excite(self, n: int, *, rate: float, rng: np.random.Generator) -> np.ndarray:
        """The band's excitation command A (bar), shape (n,): eq. 3 steps or eq. 4 sines."""
        if self.excitation == "step":
            return step_excitation(
                n,
                rate=rate,
                rng=rng,
                p_update=self.p_update,
                dwell=self.dwell,
                amplitude=self.amplitude,
            )
        assert self.freq_range is not None
        return sine_excitation(
            n, rate=rate, rng=rng, amplitude=self.amplitude, freq_range=self.freq_range
        )

    def to_dict(self) -> dict[str, Any]:
        """The band as its [[band]] entry (its index is its position in the table)."""
        out: dict[str, Any] = {
            "name": self.name,
            "excitation": self.excitation,
            "serves_from": self.serves_from,
            "amplitude": self.amplitude,
        }
        if self.excitation == "sine":
            out["freq_range"] = list(self.freq_range or ())
        else:
            out["p_update"], out["dwell"] = self.p_update, self.dwell
        return out


@dataclass(frozen=True)
class Bands:
    """An ordered table of bands: serves_from strictly increasing from 0 Hz, names distinct."""

    bands: tuple[Band, ...]
    source: str = "<table>"  # the file it came from

    def __post_init__(self) -> None:
        bands = tuple(self.bands)
        object.__setattr__(self, "bands", bands)
        if not bands:
            raise ValueError(f"{self.source}: a bands table needs at least one band")
        names = [b.name for b in bands]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.source}: band names must be distinct, got {names}")
        edges = [b.serves_from for b in bands]
        if edges[0] != 0.0 or any(b <= a for a, b in itertools.pairwise(edges)):
            raise ValueError(
                f"{self.source}: serves_from must start at 0 Hz and strictly increase, got {edges}"
            )
        if [b.index for b in bands] != list(range(len(bands))):
            raise ValueError(f"{self.source}: band indices must be 0..{len(bands) - 1} in order")

    def __len__(self) -> int:
        return len(self.bands)

    def __iter__(self) -> Iterator[Band]:
        return iter(self.bands)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bands)

    @property
    def edges(self) -> np.ndarray:
        """serves_from of every band but the first (Hz), ascending: the classification edges."""
        return np.array([b.serves_from for b in self.bands[1:]])

    def __getitem__(self, name: str) -> Band:
        for b in self.bands:
            if b.name == name:
                return b
        raise ValueError(f"band must be one of {self.names}, got {name!r}")

    def band_of(self, frequency: np.ndarray | float) -> np.ndarray:
        """The index of the band serving each dominant frequency (Hz): the largest i with
        serves_from_i <= f (a frequency below every edge, 0 Hz a set point, is band 0)."""
        return np.searchsorted(self.edges, np.asarray(frequency, dtype=float), side="right")

    def to_dict(self) -> dict[str, Any]:
        return {"band": [b.to_dict() for b in self.bands]}


def bands_from_entries(entries: Sequence[Any], *, source: str = "<table>") -> Bands:
    """A Bands table from its [[band]] entries (parsed TOML), each field checked."""
    check = FileCheck(source, _REMEDY)
    items = check.sequence(entries, "band")
    out = []
    allowed = ("name", "excitation", "serves_from", "amplitude", "freq_range", "p_update", "dwell")
    for i, raw in enumerate(items):
        f = f"band[{i}]"
        entry = check.mapping(raw, f, ("name", "excitation", "serves_from"))
        unknown = sorted(set(entry) - set(allowed))
        if unknown:
            raise check.error(
                f"{f}.{unknown[0]}", entry[unknown[0]], f"one of the fields {allowed}"
            )
        kw: dict[str, Any] = {
            "name": check.string(entry["name"], f"{f}.name"),
            "excitation": check.string(entry["excitation"], f"{f}.excitation", EXCITATION_KINDS),
            "serves_from": float(check.number(entry["serves_from"], f"{f}.serves_from", lo=0.0)),
            "index": i,
        }
        if "amplitude" in entry:
            kw["amplitude"] = float(
                check.number(entry["amplitude"], f"{f}.amplitude", lo=0.0, lo_open=True)
            )
        if "freq_range" in entry:
            lo, hi = check.numbers(entry["freq_range"], f"{f}.freq_range", length=2, lo=0.0)
            kw["freq_range"] = (float(lo), float(hi))
        if "p_update" in entry:
            kw["p_update"] = float(check.number(entry["p_update"], f"{f}.p_update", lo=0.0, hi=1.0))
        if "dwell" in entry:
            kw["dwell"] = float(check.number(entry["dwell"], f"{f}.dwell", lo=0.0))
        try:
            out.append(Band(**kw))
        except ValueError as exc:
            raise ValueError(f"{source}: {f}: {exc}; {_REMEDY}") from None
    return Bands(tuple(out), source=str(source))


def load_bands(path: str | Path = PAPER_BANDS_PATH) -> Bands:
    """The bands table of a TOML file of [[band]] entries (default: the paper's two)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such bands table; {_REMEDY}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not TOML ({exc}); {_REMEDY}") from None
    extra = sorted(set(raw) - {"band"})
    if extra:
        raise ValueError(f"{path}: unknown table {extra[0]!r}; only [[band]] entries belong here")
    if "band" not in raw:
        raise ValueError(f"{path}: no [[band]] entries; {_REMEDY}")
    return bands_from_entries(raw["band"], source=str(path))


PAPER_BANDS = load_bands()
