"""mypy (offline) over the srm packages, as configured in pyproject.toml's [tool.mypy].

The editable install maps srm.twin .. srm.experiments onto the top-level folders with an import
hook, which mypy does not follow; a folder of symbolic links, srm/<room> -> <room>/, on
MYPYPATH gives it the same module names. Modules not yet clean are listed in pyproject.toml
(``ignore_errors``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOMS = ("twin", "sysid", "learn", "control", "experiments")


def _srm_tree() -> Path:
    """A stable srm/ namespace of links beside the pytest cache (stable: mypy's cache stays hot)."""
    root = REPO / ".pytest_cache" / "mypy_path"
    (root / "srm").mkdir(parents=True, exist_ok=True)
    for room in ROOMS:
        link = root / "srm" / room
        if not link.is_symlink():
            link.symlink_to(REPO / room, target_is_directory=True)
    return root


@pytest.mark.slow
def test_mypy_is_clean_over_the_srm_packages():
    pytest.importorskip("mypy")
    env = os.environ | {"MYPYPATH": str(_srm_tree())}
    cache = REPO / ".pytest_cache" / "mypy_cache"
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(cache)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
