"""Fixtures shared across the test rooms."""

from __future__ import annotations

import os

import pytest

REQUIRE_ENV = "SRM_REQUIRE_NATIVE_PLUGIN"  # "1" (CI): a missing plugin fails instead of skipping


@pytest.fixture(scope="module")
def native() -> None:
    """The native srm.hysteresis plugin, registered; skipped where it cannot load (no compiler at
    install time), failed instead under SRM_REQUIRE_NATIVE_PLUGIN=1."""
    from srm.twin import plugin

    if not plugin.load():
        reason = f"srm.hysteresis plugin not available: {plugin.unavailable_reason()}"
        if os.environ.get(REQUIRE_ENV) == "1":
            pytest.fail(f"{reason} ({REQUIRE_ENV}=1)")
        pytest.skip(reason)
