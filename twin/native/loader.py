"""Register the native plugin ``srm.hysteresis`` with MuJoCo: the ``mujoco.plugins`` entry point.

Kept apart from ``srm.twin.plugin`` (which imports mujoco and the Python element) so that the
entry point, which ``import mujoco`` runs, never re-enters a module that is itself importing
mujoco. Nothing here compiles: the library is built at install time.
"""

from __future__ import annotations

import ctypes
import functools
import os
import warnings

import mujoco
from srm.twin.native import build as native_build

PLUGIN_NAME = "srm.hysteresis"
DISABLE_ENV = "SRM_NATIVE_PLUGIN"  # "0": never load the plugin (the twin uses the Python element)

_state: dict[str, str | None] = {"library": None, "failure": None}


@functools.cache
def _libmujoco() -> ctypes.CDLL:
    lib = ctypes.CDLL(str(native_build.mujoco_library()))  # the bindings' own, already loaded
    lib.mjp_getPlugin.restype = ctypes.c_void_p
    lib.mjp_getPlugin.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
    return lib


def plugin_slot() -> int:
    """MuJoCo's registration slot of ``srm.hysteresis`` (``mjModel.plugin`` entries), -1 if none."""
    try:
        lib = _libmujoco()
    except (native_build.BuildError, OSError):
        return -1
    slot = ctypes.c_int(-1)
    found = lib.mjp_getPlugin(PLUGIN_NAME.encode(), ctypes.byref(slot))
    return slot.value if found else -1


def is_loaded() -> bool:
    """Whether ``srm.hysteresis`` is registered with MuJoCo in this process."""
    return plugin_slot() >= 0


def load() -> bool:
    """Register the plugin built at install time; call before compiling a model that uses it.

    Returns True when the plugin is registered. Where it cannot be (not built for want of a C
    compiler at install time, built against another mujoco version or an older source, or
    ``SRM_NATIVE_PLUGIN=0``) returns False and warns once, so the caller falls back to the Python
    element. Never compiles anything. Also the ``mujoco.plugins`` entry point.
    """
    if is_loaded():
        return True
    if _state["failure"] is not None:
        return False
    library = native_build.library_dir() / native_build.library_name()
    if os.environ.get(DISABLE_ENV, "1").strip() == "0":
        reason: str | None = f"disabled by {DISABLE_ENV}=0"
    else:
        reason = native_build.problem(mujoco.__version__)
    if reason is None:
        try:
            mujoco.mj_loadPluginLibrary(str(library))
            if is_loaded():
                _state["library"] = str(library)
                return True
            reason = f"{library} registered no plugin {PLUGIN_NAME!r} (see MuJoCo's warning)"
        except (OSError, mujoco.FatalError) as exc:
            reason = f"{library} does not load: {exc}"
    _state["failure"] = reason
    warnings.warn(
        f"native hysteresis plugin {PLUGIN_NAME!r} unavailable: {reason}; "
        "falling back to the Python element of twin.hysteresis",
        RuntimeWarning,
        stacklevel=2,
    )
    return False


def library_path() -> str | None:
    """The plugin library this process loaded, or None."""
    return _state["library"]


def unavailable_reason() -> str | None:
    """Why ``load()`` failed in this process, or None (not tried, or loaded)."""
    return _state["failure"]
