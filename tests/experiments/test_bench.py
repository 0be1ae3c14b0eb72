"""``srm bench``'s soak: an hour of simulated time in the default profile, here two minutes."""

from __future__ import annotations

import math

from srm.experiments.bench import bench_soak
from srm.twin.params import load_params


def test_soak_reports_the_rss_growth_of_a_long_run():
    row = bench_soak(load_params(), seconds=120.0)
    assert row["soak_simulated_s"] == 120.0
    assert row["soak_realtime_factor"] > 0
    assert math.isfinite(row["soak_rss_growth_mb_per_hour"])
    # Nothing is kept per sample: 3000 samples of a leak of even one small array would show.
    assert abs(row["soak_rss_growth_mb"]) < 20.0
