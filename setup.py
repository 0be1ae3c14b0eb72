"""Builds the native srm.hysteresis plugin at install time; everything else is in pyproject.toml.

The plugin is a MuJoCo engine plugin (loaded with mj_loadPluginLibrary), not a Python extension
module, so the build step runs twin/native/build.py's own compile (its exact flags keep the plugin
bit-identical to the Python element) instead of setuptools' compiler. Without a C compiler the
install still succeeds: the step warns and the twin runs the Python element.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
NATIVE = ROOT / "twin" / "native"


def _native_build():
    # by path: the project is not importable while it is being built
    spec = importlib.util.spec_from_file_location("_srm_native_build", NATIVE / "build.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


class BuildPlugin(build_ext):
    """Compile the plugin into the package's ``_build/`` (in the source tree when editable)."""

    def run(self) -> None:
        native_build = _native_build()
        if self.inplace or self.editable_mode:
            directory = NATIVE / "_build"
        else:
            directory = Path(self.build_lib) / "srm" / "twin" / "native" / "_build"
        self._outputs = []
        try:
            library = native_build.build(directory, force=True)
        except native_build.BuildError as exc:
            print(
                f"WARNING: the native srm.hysteresis plugin was not built ({exc}); the twin will "
                "run the Python element. Install a C compiler (gcc) and reinstall to get it.",
                file=sys.stderr,
            )
            return
        self._outputs = [str(library), str(directory / native_build.STAMP_NAME)]
        print(f"built the srm.hysteresis plugin: {library}")

    def get_outputs(self) -> list[str]:
        return list(getattr(self, "_outputs", []))

    def get_output_mapping(self) -> dict[str, str]:
        return {}


setup(
    # declared so that setuptools runs build_ext and tags the wheel as platform-specific
    ext_modules=[
        Extension("srm.twin.native._build.libsrm_hysteresis", ["twin/native/srm_hysteresis.c"])
    ],
    cmdclass={"build_ext": BuildPlugin},
)
