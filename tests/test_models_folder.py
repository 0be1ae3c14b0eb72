"""models/ is a Menagerie-style model folder: README, LICENSE, CHANGELOG and a rendered picture."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import tomllib
import zlib
from pathlib import Path

import pytest
from srm.experiments import model_picture
from srm.twin.params import MODELS_DIR

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, after checking its signature and its IHDR chunk's CRC."""
    assert data[:8] == PNG_SIGNATURE, "not a PNG"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    body = data[16 : 16 + length]
    (crc,) = struct.unpack(">I", data[16 + length : 20 + length])
    assert zlib.crc32(kind + body) == crc, "corrupt IHDR"
    assert data.rstrip(b"\0").endswith(b"IEND\xaeB`\x82"), "truncated PNG"
    width, height = struct.unpack(">II", body[:8])
    return width, height


def test_the_folder_holds_readme_license_changelog_and_picture():
    for name in ("README.md", "LICENSE", "CHANGELOG.md", "srm.png", "srm.toml", "srm.xml"):
        assert (MODELS_DIR / name).is_file(), name
    assert "Apache License" in (MODELS_DIR / "LICENSE").read_text()
    assert "Version 2.0, January 2004" in (MODELS_DIR / "LICENSE").read_text()
    readme = (MODELS_DIR / "README.md").read_text()
    assert "](srm.png)" in readme
    assert "srm.hysteresis" in readme and "MuJoCo >= 4.0" in readme


def test_the_committed_picture_is_a_png_of_the_expected_size():
    data = (MODELS_DIR / "srm.png").read_bytes()
    assert _png_size(data) == (model_picture.WIDTH, model_picture.HEIGHT)
    assert len(data) > 20_000  # a rendered scene, not a blank frame


def test_the_readme_lists_every_parameter_of_srm_toml():
    params = tomllib.loads((MODELS_DIR / "srm.toml").read_text())
    readme = (MODELS_DIR / "README.md").read_text()
    missing = [f"{s}.{k}" for s, t in params.items() for k in t if f"`{s}.{k}`" not in readme]
    assert not missing, f"models/README.md's parameter table lacks {missing}"


def test_the_picture_regenerates_offscreen(tmp_path):
    """``python -m srm.experiments.model_picture`` (a subprocess: MUJOCO_GL must be set before
    mujoco is imported); skipped where neither EGL nor OSMesa gives an offscreen context."""
    out = tmp_path / "srm.png"
    errors = []
    for gl in ("egl", "osmesa"):
        env = os.environ | {"MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl}
        proc = subprocess.run(
            [sys.executable, "-m", "srm.experiments.model_picture", "--out", str(out)],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        if proc.returncode == 0:
            break
        errors.append(f"{gl}: {proc.stderr.strip().splitlines()[-1:]}")
    else:
        pytest.skip(f"no offscreen GL: {errors}")
    assert _png_size(Path(out).read_bytes()) == (model_picture.WIDTH, model_picture.HEIGHT)
