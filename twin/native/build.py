"""Compile the native hysteresis plugin against a mujoco wheel, and check a built one before use.

``setup.py`` runs ``build`` at install time (``pip install``), against the mujoco of the build
environment; the library and a stamp (mujoco version, source digest) go to ``twin/native/_build/``
(an editable install) or the installed package. ``srm.twin.plugin`` loads that library only when
``problem`` finds nothing wrong with it: no compiler runs at import or at load.

Explicit rebuild against the mujoco of this environment: ``python -m srm.twin.native.build``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

SOURCE = Path(__file__).with_name("srm_hysteresis.c")
LIBRARY_DIR = Path(__file__).with_name("_build")
LIBRARY_DIR_ENV = "SRM_NATIVE_DIR"  # overrides the directory of the library and its stamp
COMPILER_ENV = "CC"  # overrides the compiler
STAMP_NAME = "libsrm_hysteresis.json"
REBUILD_HINT = "python -m srm.twin.native.build"
# -ffp-contract=off: no fused multiply-adds, so every operation rounds as numpy's does.
CFLAGS = ("-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-Wall", "-Wextra")


class BuildError(RuntimeError):
    """The plugin cannot be built here (no compiler, no mujoco library, or a failed compile)."""


@dataclass(frozen=True)
class Toolchain:
    """What a build needs: a C compiler and a mujoco wheel's headers, library and version."""

    compiler: str
    include_dir: Path
    library: Path
    mujoco_version: str


def library_name() -> str:
    return "libsrm_hysteresis" + (".dylib" if sys.platform == "darwin" else ".so")


def library_dir() -> Path:
    """Where the library and its stamp live: ``$SRM_NATIVE_DIR``, else ``_build/`` beside this."""
    return Path(os.environ[LIBRARY_DIR_ENV]) if os.environ.get(LIBRARY_DIR_ENV) else LIBRARY_DIR


def mujoco_library(root: Path | None = None) -> Path:
    """The shared library of the mujoco wheel at ``root`` (default: the imported one)."""
    if root is None:
        import mujoco

        root = Path(mujoco.__file__).parent
    patterns = ("libmujoco*.dylib",) if sys.platform == "darwin" else ("libmujoco.so.*",)
    found = sorted(p for pattern in patterns for p in root.glob(pattern) if p.is_file())
    if not found:
        raise BuildError(f"no mujoco shared library ({', '.join(patterns)}) in {root}")
    return found[-1]


def find_toolchain() -> Toolchain:
    """Locate the compiler (``$CC``, else gcc, cc or clang) and the imported mujoco wheel."""
    if sys.platform.startswith("win"):
        raise BuildError("building the plugin is supported on Linux and macOS only")
    candidates = [os.environ[COMPILER_ENV]] if os.environ.get(COMPILER_ENV) else []
    candidates += ["gcc", "cc", "clang"]
    compiler = next((c for c in (shutil.which(c) for c in candidates) if c), None)
    if compiler is None:
        raise BuildError(f"no C compiler found (tried {', '.join(candidates)})")
    try:
        import mujoco
    except ImportError as exc:
        raise BuildError(f"mujoco is not importable: {exc}") from exc
    root = Path(mujoco.__file__).parent
    include_dir = root / "include"
    if not (include_dir / "mujoco" / "mjplugin.h").is_file():
        raise BuildError(f"the mujoco wheel has no headers at {include_dir}")
    return Toolchain(compiler, include_dir, mujoco_library(root), mujoco.__version__)


def source_digest() -> str:
    return hashlib.sha256(SOURCE.read_bytes()).hexdigest()


def compile_command(toolchain: Toolchain, output: Path) -> list[str]:
    """The compiler invocation that builds ``output``.

    Linked by soname, without an rpath: the build's mujoco may live in pip's temporary build
    environment, and at load the bindings' own libmujoco (same soname) is already in the process.
    """
    if sys.platform == "darwin":
        link = ["-undefined", "dynamic_lookup"]
    else:
        link = [f"-L{toolchain.library.parent}", f"-l:{toolchain.library.name}"]
    return [
        toolchain.compiler,
        *CFLAGS,
        f"-I{toolchain.include_dir}",
        str(SOURCE),
        "-o",
        str(output),
        *link,
        "-lm",
    ]


def _stamp(toolchain: Toolchain) -> dict[str, str]:
    return {
        "mujoco": toolchain.mujoco_version,
        "mujoco_library": toolchain.library.name,
        "source_sha256": source_digest(),
        "compiler": toolchain.compiler,
        "cflags": " ".join(CFLAGS),
        "machine": platform.machine(),
    }


def read_stamp(directory: Path | None = None) -> dict[str, str] | None:
    """The stamp of the library in ``directory`` (default ``library_dir()``), None if absent."""
    path = (directory or library_dir()) / STAMP_NAME
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def problem(mujoco_version: str, directory: Path | None = None) -> str | None:
    """Why the built library in ``directory`` must not be loaded with this mujoco, else None."""
    directory = directory or library_dir()
    library = directory / library_name()
    stamp = read_stamp(directory)
    if not library.is_file() or stamp is None:
        return (
            f"no plugin library was built at {library} (a C compiler is needed at install "
            f'time: install gcc, then `pip install -e ".[dev]"` again or `{REBUILD_HINT}`)'
        )
    if stamp.get("mujoco") != mujoco_version:
        return (
            f"{library} was built against mujoco {stamp.get('mujoco')}, this is mujoco "
            f"{mujoco_version} (rebuild: `{REBUILD_HINT}`)"
        )
    if SOURCE.is_file() and stamp.get("source_sha256") != source_digest():
        return f"{SOURCE.name} changed after {library} was built (rebuild: `{REBUILD_HINT}`)"
    return None


def build(directory: Path | None = None, *, force: bool = False) -> Path:
    """Build the plugin into ``directory`` (default ``library_dir()``) against the imported mujoco,
    unless an up-to-date build is there (or ``force``); return the library's path.

    The library and its stamp are written to temporary files and renamed into place, so a
    concurrent process never loads a half-written library.
    """
    toolchain = find_toolchain()
    directory = Path(directory or library_dir())
    try:
        directory.mkdir(parents=True, exist_ok=True)
        ignore = directory / ".gitignore"  # a self-ignoring build directory in a checkout
        if directory.name == LIBRARY_DIR.name and not ignore.exists():
            ignore.write_text("# built by twin/native/build.py\n*\n")
    except OSError as exc:
        raise BuildError(f"cannot write to {directory}: {exc}") from exc
    target = directory / library_name()
    stamp = _stamp(toolchain)
    if not force and target.is_file() and read_stamp(directory) == stamp:
        return target
    fd, tmp_name = tempfile.mkstemp(prefix=".srm-", suffix=target.suffix, dir=directory)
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
        tmp.write_text(json.dumps(stamp, indent=1) + "\n")
        os.replace(tmp, directory / STAMP_NAME)
    finally:
        tmp.unlink(missing_ok=True)
    return target


def main(argv: list[str] | None = None) -> int:
    """Rebuild the plugin against this environment's mujoco and print its path (exit 1 if not)."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    try:
        print(build(force=args.force))
    except BuildError as exc:
        print(f"srm.hysteresis plugin not built: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
