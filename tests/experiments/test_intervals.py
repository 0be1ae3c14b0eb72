"""The evaluation's statistics: t intervals that cover, paired judgements that cannot be fooled by a
value that was not measured."""

from __future__ import annotations

import math

import numpy as np
import pytest
from srm.experiments import intervals as st


def test_the_t_quantile_is_students():
    # Tabulated two-sided 95% values of Student's t.
    assert st.t_quantile(5) == pytest.approx(2.7764451, rel=1e-6)
    assert st.t_quantile(2) == pytest.approx(12.7062047, rel=1e-6)
    assert st.t_quantile(10**6) == pytest.approx(1.959964, rel=1e-5)  # the normal limit
    with pytest.raises(ValueError, match="n >= 2"):
        st.t_quantile(1)


def test_the_interval_is_mean_plus_minus_t_s_over_root_n():
    v = [0.10, 0.12, 0.11, 0.13, 0.09]
    iv = st.mean_interval(v)
    half = st.t_quantile(5) * np.std(v, ddof=1) / math.sqrt(5)
    assert iv.finite and iv.n == 5
    assert iv.mean == pytest.approx(0.11)
    assert (iv.lo, iv.hi) == pytest.approx((0.11 - half, 0.11 + half))


def test_the_interval_covers_the_true_mean_95_percent_of_the_time():
    rng = np.random.default_rng(20261217)
    trials, n, mu = 4000, 5, 0.3
    hits = 0
    for _ in range(trials):
        iv = st.mean_interval(rng.normal(mu, 0.05, n).tolist())
        hits += iv.lo <= mu <= iv.hi
    # binomial standard error at p = 0.95 over 4000 trials: 0.0034; allow 4 of them
    assert abs(hits / trials - 0.95) < 0.014


@pytest.mark.parametrize("bad", [math.nan, math.inf, None])
def test_one_value_not_measured_makes_the_interval_undefined(bad):
    iv = st.mean_interval([0.1, bad, 0.1])
    assert not iv.finite and math.isnan(iv.lo) and math.isnan(iv.hi)
    assert iv.to_dict()["lo"] is None and iv.text() == "failed"
    assert not st.mean_interval([0.1]).finite  # one seed: no interval


def test_a_paired_comparison_judges_the_difference_not_the_two_spreads():
    # b varies a lot between seeds, a is always b - 0.01: unpaired intervals would overlap, the
    # paired difference is -0.01 exactly.
    b = [0.10, 0.30, 0.20, 0.50, 0.40]
    a = [x - 0.01 for x in b]
    c = st.paired_less(a, b)
    assert c.status == st.REPRODUCED
    assert c.difference.mean == pytest.approx(-0.01)
    assert st.paired_less(b, a).status == st.CONTRADICTED
    noisy = [x + e for x, e in zip(b, [0.02, -0.03, 0.01, -0.02, 0.025], strict=True)]
    assert st.paired_less(noisy, b).status == st.NOT_RESOLVED
    # "a < 1.1 b": d = a - 1.1 b
    assert st.paired_less(b, b, factor=1.1).status == st.REPRODUCED


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, None])
def test_a_non_finite_value_can_never_be_reproduced(bad):
    b = [0.2, 0.2, 0.2, 0.2, 0.2]
    for side in ("a", "b"):
        a = [0.1, 0.1, 0.1, 0.1, 0.1]
        vals = {"a": list(a), "b": list(b)}
        vals[side][2] = bad
        c = st.paired_less(vals["a"], vals["b"])
        assert c.status == st.FAILED
    assert st.combine([st.REPRODUCED, st.FAILED]) == st.FAILED
    assert st.combine([st.REPRODUCED, st.REPRODUCED]) == st.REPRODUCED
    assert st.combine([st.REPRODUCED, st.NOT_RESOLVED]) == st.NOT_RESOLVED
    assert st.combine([st.REPRODUCED, st.CONTRADICTED]) == st.CONTRADICTED


def test_paired_values_must_pair():
    with pytest.raises(ValueError, match="one per seed"):
        st.paired_less([0.1, 0.2], [0.1])
