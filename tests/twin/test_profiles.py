"""perturb(): seeded log-normal draws of a twin around a nominal one."""

from __future__ import annotations

import math

import numpy as np
import pytest
from srm.twin.params import ParameterError, load_params
from srm.twin.profiles import perturb, spread_fields

SPREADS = {
    "material.youngs_modulus": 0.1,
    "material.density": 0.05,
    "pneumatics.gain_efficiency": 0.1,
}


def test_the_same_seed_draws_the_same_twin():
    p = load_params()
    a = perturb(p, np.random.default_rng(7), SPREADS)
    b = perturb(p, np.random.default_rng(7), SPREADS)
    c = perturb(p, np.random.default_rng(8), SPREADS)
    assert a.digest() == b.digest() != c.digest() != p.digest()
    # Only the named parameters move.
    assert a.geometry == p.geometry and a.hysteresis == p.hysteresis


def test_a_zero_spread_keeps_the_nominal_value():
    p = load_params()
    q = perturb(p, np.random.default_rng(0), {"material.youngs_modulus": 0.0})
    assert q.material.youngs_modulus == p.material.youngs_modulus


def test_the_factors_are_log_normal_with_the_given_spread():
    p = load_params()
    rng = np.random.default_rng(1)
    s = 0.1
    logs = [
        math.log(perturb(p, rng, {"material.damping": s}).material.damping / p.material.damping)
        for _ in range(2000)
    ]
    # Standard errors for 2000 draws: mean s/sqrt(n) = 2.2e-3, std about s/sqrt(2n) = 1.6e-3.
    assert abs(np.mean(logs)) < 4 * s / math.sqrt(2000)
    assert abs(np.std(logs) - s) < 4 * s / math.sqrt(2 * 2000)


@pytest.mark.parametrize(
    ("spreads", "match"),
    [
        ({"material.nope": 0.1}, "unknown key"),
        ({"youngs_modulus": 0.1}, "section.key"),
        ({"hysteresis.type": 0.1}, "not a real-valued"),
        ({"simulation.n_links": 0.1}, "not a real-valued"),
        ({"material.density": -0.1}, "out of range"),
        ({"material.density": True}, "out of range"),
        ({"material.density": 2.0}, "out of range"),
    ],
)
def test_bad_spreads_are_refused(spreads, match):
    with pytest.raises(ParameterError, match=match):
        perturb(load_params(), np.random.default_rng(0), spreads)


def test_every_listed_field_is_drawn_or_refused_by_its_bounds():
    """A parameter at a bound of its range (bw_n = 1) gets a draw beyond it half the time: that
    draw is refused, naming the parameter; every other field draws a valid twin."""
    p = load_params()
    for name in spread_fields(p):
        try:
            q = perturb(p, np.random.default_rng(3), {name: 0.01})
        except ParameterError as exc:
            assert str(exc).startswith(name), exc
            assert "out of range" in str(exc)
        else:
            section, key = name.split(".")
            assert getattr(getattr(q, section), key) != getattr(getattr(p, section), key)
