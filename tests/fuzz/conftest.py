"""Hypothesis profiles of the fuzz suite: quick by default (CI); ``HYPOTHESIS_PROFILE=long``: more.

The profiles are applied by the fuzz tests themselves (``@FUZZ``), not loaded globally, so the
other hypothesis tests of the project keep their own settings.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# deadline None: one example compiles a MuJoCo model or steps a twin, whose time varies with the
# load of the shared machine; that is not what the suite tests.
settings.register_profile(
    "srm-fuzz-ci",
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "srm-fuzz-long",
    max_examples=2000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

PROFILE = "srm-fuzz-long" if os.environ.get("HYPOTHESIS_PROFILE") == "long" else "srm-fuzz-ci"
FUZZ = settings.get_profile(PROFILE)
