"""Compile the native hysteresis plugin against the installed mujoco wheel, into a cache directory.

The library is named by a digest of everything that shapes it (the C source, the mujoco version and
library, the compiler and its flags), so a changed source or an upgraded mujoco builds a fresh one
and an unchanged setup reuses it. Builds go to a temporary file that is renamed into place, so
concurrent processes never load a half-written library.

Command line (used by ``.ci/run``): ``python -m srm.twin.native.build [--force]`` prints the path.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco

SOURCE = Path(__file__).with_name("srm_hysteresis.c")
LIBRARY_STEM = "libsrm_hysteresis"
LOCAL_CACHE = Path(__file__).with_name("_build")
CACHE_ENV = "SRM_NATIVE_CACHE"  # overrides the cache directory
COMPILER_ENV = "CC"  # overrides the compiler
# -ffp-contract=off: no fused multiply-adds, so every operation rounds as numpy's does.
CFLAGS = ("-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-Wall", "-Wextra")


class BuildError(RuntimeError):
    """The plugin cannot be built here (no compiler, no mujoco library, or a failed compile)."""


@dataclass(frozen=True)
class Toolchain:
    """What a build needs: a C compiler and the wheel's headers and shared library."""

    compiler: str
    include_dir: Path
    library: Path


def _suffix() -> str:
    return ".dylib" if sys.platform == "darwin" else ".so"


def mujoco_library() -> Path:
    """The shared library of the installed mujoco wheel (``libmujoco.so.*`` on Linux)."""
    root = Path(mujoco.__file__).parent
    patterns = ("libmujoco*.dylib",) if sys.platform == "darwin" else ("libmujoco.so.*",)
    found = sorted(p for pattern in patterns for p in root.glob(pattern) if p.is_file())
    if not found:
        raise BuildError(f"no mujoco shared library ({', '.join(patterns)}) in {root}")
    return found[-1]


def find_toolchain() -> Toolchain:
    """Locate the compiler (``$CC``, else gcc, cc or clang) and the wheel's headers and library."""
    if sys.platform.startswith("win"):
        raise BuildError("building the plugin is supported on Linux and macOS only")
    candidates = [os.environ[COMPILER_ENV]] if os.environ.get(COMPILER_ENV) else []
    candidates += ["gcc", "cc", "clang"]
    compiler = next((c for c in (shutil.which(c) for c in candidates) if c), None)
    if compiler is None:
        raise BuildError(f"no C compiler found (tried {', '.join(candidates)})")
    include_dir = Path(mujoco.__file__).parent / "include"
    if not (include_dir / "mujoco" / "mjplugin.h").is_file():
        raise BuildError(f"the mujoco wheel has no headers at {include_dir}")
    return Toolchain(compiler=compiler, include_dir=include_dir, library=mujoco_library())


def _compiler_version(compiler: str) -> str:
    try:
        out = subprocess.run(
            [compiler, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.SubprocessError) as exc:
        raise BuildError(f"the compiler {compiler} does not run: {exc}") from exc
    return out.stdout.splitlines()[0] if out.stdout else ""


def build_key(toolchain: Toolchain) -> str:
    """Digest of the source, mujoco version and library, compiler and flags (16 hex digits)."""
    h = hashlib.sha256()
    h.update(SOURCE.read_bytes())
    for part in (
        mujoco.__version__,
        toolchain.library.name,
        str(toolchain.library.stat().st_size),
        _compiler_version(toolchain.compiler),
        platform.machine(),
        " ".join(CFLAGS),
    ):
        h.update(b"\0" + part.encode())
    return h.hexdigest()[:16]


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        ignore = directory / ".gitignore"  # a self-ignoring cache, as .pytest_cache does
        if not ignore.exists():
            ignore.write_text("# build cache of twin/native/build.py\n*\n")
    except OSError:
        return False
    return os.access(directory, os.W_OK)


def cache_dir() -> Path:
    """Where built libraries go: ``$SRM_NATIVE_CACHE``, else ``twin/native/_build/`` (it ignores
    itself for git) when writable, else ``$XDG_CACHE_HOME/srm-twin`` (``~/.cache/srm-twin``)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    if _writable(LOCAL_CACHE):
        return LOCAL_CACHE
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "srm-twin"


def compile_command(toolchain: Toolchain, output: Path) -> list[str]:
    """The compiler invocation that builds ``output`` (rpath to the wheel's library directory)."""
    libdir = toolchain.library.parent
    return [
        toolchain.compiler,
        *CFLAGS,
        f"-I{toolchain.include_dir}",
        str(SOURCE),
        "-o",
        str(output),
        str(toolchain.library),
        f"-Wl,-rpath,{libdir}",
        "-lm",
    ]


def build(*, force: bool = False, cache: Path | None = None) -> Path:
    """Build the plugin library if its cached copy is missing (or ``force``); return its path."""
    toolchain = find_toolchain()
    directory = Path(cache) if cache is not None else cache_dir()
    if not _writable(directory):
        raise BuildError(f"the cache directory {directory} is not writable")
    target = directory / f"{LIBRARY_STEM}-{build_key(toolchain)}{_suffix()}"
    if target.is_file() and not force:
        return target
    fd, tmp_name = tempfile.mkstemp(prefix=f".{LIBRARY_STEM}-", suffix=_suffix(), dir=directory)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        try:
            result = subprocess.run(
                compile_command(toolchain, tmp),
                capture_output=True,
                text=True,
                timeout=300,
                check=False,
            )
        except (OSError, subprocess.SubprocessError) as exc:
            raise BuildError(f"{toolchain.compiler} failed to run: {exc}") from exc
        if result.returncode != 0:
            raise BuildError(
                f"{toolchain.compiler} failed (exit {result.returncode}) on {SOURCE.name}:\n"
                f"{result.stderr.strip()}"
            )
        tmp.chmod(0o755)
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)
    if directory == LOCAL_CACHE:  # one checkout, one source: older builds are stale
        for stale in directory.glob(f"{LIBRARY_STEM}-*{_suffix()}"):
            if stale != target:
                stale.unlink(missing_ok=True)  # a loaded copy stays mapped where it is in use
    return target


def main(argv: list[str] | None = None) -> int:
    """Build (or find) the plugin and print its path; exit status 1 with the reason if it fails."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="rebuild even if cached")
    args = parser.parse_args(argv)
    try:
        print(build(force=args.force))
    except BuildError as exc:
        print(f"srm.hysteresis plugin not built: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
