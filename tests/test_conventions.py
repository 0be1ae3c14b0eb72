"""The repository's conventions for a newcomer: the two Quickstart commands are Makefile targets
that set up and run what the README says, the docs are self-contained, and the license, citation
and changelog agree with pyproject.toml."""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
CPU_INDEX = "https://download.pytorch.org/whl/cpu"
# Paths outside the repository that no file may point to (spelled in parts, so this file does not).
OUTSIDE = ("DESIGN" + ".md", ".." + "/shared")
SKIP_DIRS = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", ".mypy_cache"}
SKIP_DIRS |= {".hypothesis", "build", "_build", "runs", "out", ".ipynb_checkpoints"}


def _section(text: str, heading: str) -> str:
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert match, f"README.md has no '## {heading}' section"
    return match.group(1)


def _quickstart_commands() -> list[str]:
    section = _section((ROOT / "README.md").read_text(), "Quickstart")
    block = re.search(r"^```\w*\n(.*?)^```", section, re.M | re.S)
    assert block, "the Quickstart has no code block"
    return [line.strip() for line in block.group(1).splitlines() if line.strip()]


# An outer make (`make test` runs these tests) passes its command-line variables on through
# MAKEFLAGS; the dry runs below show the Makefile's own defaults.
MAKE_ENV = ("MAKEFLAGS", "MFLAGS", "MAKEOVERRIDES", "MAKELEVEL", "TORCH_INDEX", "PYTEST_ARGS")
MAKE_ENV += ("OUT", "REPRODUCE_ARGS", "VENV", "PYTHON", "TORCH_VERSION")


def _make_dry_run(*args: str, path: str | None = None) -> str:
    """What ``make -n -B ARGS`` would run (every target remade, as from a fresh clone)."""
    make = shutil.which("make")
    if make is None:
        pytest.skip("make is not installed")
    env = {k: v for k, v in os.environ.items() if k not in MAKE_ENV}
    if path is not None:
        env["PATH"] = path
    result = subprocess.run(
        [make, "--no-print-directory", "-n", "-B", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return result.stdout


def test_quickstart_is_two_make_targets():
    commands = _quickstart_commands()
    assert commands == ["make reproduce", "make test"], commands
    makefile = (ROOT / "Makefile").read_text()
    for command in commands:
        target = command.split()[1]
        assert re.search(rf"^{target}:", makefile, re.M), f"Makefile has no target {target!r}"


def test_make_test_sets_up_then_runs_the_test_command():
    lines = _make_dry_run("test", "TORCH_INDEX=").splitlines()
    setup = [
        next(i for i, s in enumerate(lines) if " -m venv " in s),
        next(i for i, s in enumerate(lines) if "pip install" in s and "torch==" in s),
        next(i for i, s in enumerate(lines) if 'pip install -e ".[dev]"' in s),
    ]
    run = [
        lines.index(s)
        for s in ("ruff check .", "ruff format --check .", "pytest -q -n 2 --dist loadfile")
    ]
    assert setup == sorted(setup) and max(setup) < min(run) and run == sorted(run), lines
    assert any("pip install" in s and " control" in s for s in lines), "python-control missing"
    assert not any("--index-url" in s for s in lines), "TORCH_INDEX= must not name an index"


def test_make_reproduce_runs_the_main_job():
    lines = _make_dry_run("reproduce", "TORCH_INDEX=").splitlines()
    assert lines[-1].split() == ["srm", "reproduce", "--out", "runs/default"], lines
    assert any('pip install -e ".[dev]"' in s for s in lines)


def test_torch_comes_from_the_cpu_index_without_a_cuda_device():
    dirs = os.environ.get("PATH", "").split(os.pathsep)
    path = os.pathsep.join(d for d in dirs if not Path(d, "nvidia-smi").exists())
    lines = _make_dry_run("setup", path=path).splitlines()
    torch = [s for s in lines if "pip install" in s and "torch==" in s]
    assert len(torch) == 1 and f"--index-url {CPU_INDEX}" in torch[0], lines


def test_ci_calls_make_test_without_the_cpu_index():
    ci = (ROOT / ".ci" / "run").read_text()
    calls = [s.strip() for s in ci.splitlines() if s.strip().startswith("make ")]
    assert calls == ["make test TORCH_INDEX="], calls
    assert CPU_INDEX not in ci


def test_license_is_apache_2():
    assert PYPROJECT["license"] == {"text": "Apache-2.0"}
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION" in text
    assert "END OF TERMS AND CONDITIONS" in text


def test_citation_names_this_version_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    for key in ("message", "title", "authors"):
        assert cff[key], key
    assert cff["type"] == "software"
    assert str(cff["version"]) == PYPROJECT["version"]
    assert cff["license"] == PYPROJECT["license"]["text"]
    assert all(a.get("name") or a.get("family-names") for a in cff["authors"])
    (paper,) = (r for r in cff["references"] if r["type"] == "article")
    assert paper["title"] in (ROOT / "README.md").read_text().replace("\n", " ")
    assert paper["authors"]


def test_changelog_has_unreleased_and_this_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    headings = re.findall(r"^## \[([^\]]+)\]", text, re.M)
    assert headings[0] == "Unreleased", headings
    assert PYPROJECT["version"] in headings, headings
    assert "### " in _section(text, "[Unreleased]")


def test_architecture_is_linked_and_names_the_graph_and_the_files():
    assert "(ARCHITECTURE.md)" in (ROOT / "README.md").read_text()
    text = (ROOT / "ARCHITECTURE.md").read_text()
    graph = " <- ".join(
        ["srm.twin.atomic", *(f"srm.{r}" for r in ("twin", "sysid", "learn", "control"))]
    )
    assert f"{graph} <- srm.experiments" in re.sub(r" +", " ", text)
    assert "tests/test_import_graph.py" in text
    tree = ast.parse((ROOT / "experiments" / "files.py").read_text())
    names = [
        node.value.value
        for node in tree.body
        if isinstance(node, ast.Assign)
        and isinstance(node.value, ast.Constant)
        and isinstance(node.value.value, str)
        and all(isinstance(t, ast.Name) and t.id.isupper() for t in node.targets)
    ]
    assert "identification.json" in names
    missing = [n for n in names if f"`{n}" not in text]
    assert not missing, f"ARCHITECTURE.md does not describe {missing} (experiments/files.py)"


def _repository_files() -> list[Path]:
    out = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        out += [Path(dirpath, f) for f in filenames]
    return out


def test_no_file_points_outside_the_repository():
    files = _repository_files()
    assert ROOT / "README.md" in files and ROOT / ".ci" / "run" in files
    offenders = []
    for path in files:
        data = path.read_bytes()
        offenders += [f"{path.relative_to(ROOT)}: {s}" for s in OUTSIDE if s.encode() in data]
    assert not offenders, offenders
