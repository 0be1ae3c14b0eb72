"""Bands tables: the paper's two as shipped, the lookup of a frequency's band, the excitations each
band draws, and clear errors for a bad table."""

from __future__ import annotations

import numpy as np
import pytest
from srm.control.classifier import W_L
from srm.learn.bands import MODELS_DIR, PAPER_BANDS, Band, Bands, load_bands
from srm.learn.dataset import run_seeds
from srm.learn.excitation import sine_excitation, sine_segments, step_excitation

RATE = 25.0


def test_the_paper_table_is_the_papers_two_bands_split_at_w_l():
    assert PAPER_BANDS.names == ("low_omega", "high_omega")
    low, high = PAPER_BANDS.bands
    assert (low.excitation, high.excitation) == ("step", "sine")
    assert high.freq_range == (0.1, 0.167)  # eq. 4's w range, Section IV.B
    assert list(PAPER_BANDS.edges) == [W_L]  # the classifier's threshold is the one edge


def test_the_paper_bands_draw_exactly_the_default_excitations():
    low, high = PAPER_BANDS.bands
    n = 3000
    a = low.excite(n, rate=RATE, rng=np.random.default_rng(3))
    b = step_excitation(n, rate=RATE, rng=np.random.default_rng(3))
    c = high.excite(n, rate=RATE, rng=np.random.default_rng(4))
    d = sine_excitation(n, rate=RATE, rng=np.random.default_rng(4))
    assert np.array_equal(a, b) and np.array_equal(c, d)


def test_a_frequency_goes_to_the_band_whose_range_holds_it():
    bands = load_bands(MODELS_DIR / "bands_4.toml")
    assert bands.names == ("low_omega", "sine_slow", "sine_mid", "sine_fast")
    f = np.array([0.0, 0.049, 0.05, 0.08, 0.1099, 0.11, 0.15, 0.167, 0.5])
    assert list(bands.band_of(f)) == [0, 0, 1, 1, 1, 2, 2, 3, 3]
    assert list(PAPER_BANDS.band_of(f)) == [0, 0, 0, 0, 0, 1, 1, 1, 1]


def test_each_sine_band_draws_half_periods_of_its_own_range():
    for band in load_bands(MODELS_DIR / "bands_4.toml"):
        if band.excitation != "sine":
            continue
        lo, hi = band.freq_range
        seg = sine_segments(600.0, rng=np.random.default_rng(band.index), freq_range=(lo, hi))
        halves = np.diff(seg.start)
        assert halves.min() >= 0.5 / hi - 1e-12 and halves.max() <= 0.5 / lo + 1e-12


def test_bands_of_one_table_draw_independent_seeds():
    bands = load_bands(MODELS_DIR / "bands_4.toml")
    seeds = [run_seeds(0, b, 3) for b in bands]
    flat = [s for band in seeds for run in band for s in run]
    assert len(set(flat)) == len(flat)
    # the paper's two keep the seeds their names always had
    assert run_seeds(0, "high_omega", 3) == run_seeds(0, PAPER_BANDS["high_omega"], 3)


def _table(tmp_path, text):
    path = tmp_path / "bands.toml"
    path.write_text(text)
    return path


GOOD = '[[band]]\nname = "a"\nexcitation = "step"\nserves_from = 0.0\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[[band]]\nname = "a"\nexcitation = "ramp"\nserves_from = 0.0\n',
            "band\\[0\\].excitation",
        ),
        ('[[band]]\nexcitation = "step"\nserves_from = 0.0\n', "band\\[0\\].name' is missing"),
        ('[[band]]\nname = "A b"\nexcitation = "step"\nserves_from = 0.0\n', "Band.name"),
        (GOOD + '[[band]]\nname = "b"\nexcitation = "sine"\nserves_from = 0.0\n', "freq_range"),
        (
            GOOD + '[[band]]\nname = "b"\nexcitation = "sine"\nserves_from = 0.0\n'
            "freq_range = [0.1, 0.2]\n",
            "strictly increase",
        ),
        (
            GOOD + '[[band]]\nname = "a"\nexcitation = "sine"\nserves_from = 0.2\n'
            "freq_range = [0.1, 0.2]\n",
            "distinct",
        ),
        (GOOD + "freq_range = [0.1, 0.2]\n", "step band 'a' has one"),
        (GOOD + "colour = 3\n", "band\\[0\\].colour"),
        (GOOD + "[other]\nx = 1\n", "unknown table 'other'"),
        ('[[band]]\nname = "a"\nexcitation = "step"\nserves_from = 0.1\n', "start at 0 Hz"),
        (GOOD + "p_update = 1.5\n", "band\\[0\\].p_update' is 1.5"),
        ("x = [\n", "not TOML"),
    ],
)
def test_a_bad_table_is_refused_naming_the_file_and_field(tmp_path, text, message):
    path = _table(tmp_path, text)
    with pytest.raises(ValueError, match=message) as err:
        load_bands(path)
    assert str(path) in str(err.value)


def test_a_missing_table_names_its_path(tmp_path):
    with pytest.raises(ValueError, match="no such bands table"):
        load_bands(tmp_path / "none.toml")


def test_a_table_round_trips_through_its_entries():
    from srm.learn.bands import bands_from_entries

    for path in (MODELS_DIR / "bands.toml", MODELS_DIR / "bands_4.toml"):
        bands = load_bands(path)
        again = bands_from_entries(bands.to_dict()["band"], source=str(path))
        assert again == bands
    assert isinstance(PAPER_BANDS, Bands) and isinstance(PAPER_BANDS.bands[0], Band)
