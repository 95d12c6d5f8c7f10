"""The one binding to the C99 runtime library (ctypes); the shared layouts are checked at load."""

from __future__ import annotations

import ctypes
import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

__all__ = ["RuntimeError_", "load_library", "LAYOUT_VERSION", "MAX_STATES", "saturate",
           "propagate", "as_c_double_array"]

#: Must equal ``FLEXBEAM_LAYOUT_VERSION`` in ``runtime/include/flexbeam.h``.
LAYOUT_VERSION = 1
#: Must equal ``FLEXBEAM_MAX_STATES``.
MAX_STATES = 42

_STATUS_BAD_SIZE = 1


class RuntimeError_(RuntimeError):
    """The C runtime is missing, mismatched, or reported a failure."""


def _library_name() -> str:
    if sys.platform == "darwin":
        return "libflexbeam_runtime.dylib"
    if sys.platform == "win32":
        return "flexbeam_runtime.dll"
    return "libflexbeam_runtime.so"


def _candidates():
    env = os.environ.get("FLEXBEAM_RUNTIME")
    if env:
        yield Path(env)
    here = Path(__file__).resolve().parent
    yield here / _library_name()
    yield here.parents[1] / "build" / "runtime" / _library_name()


@lru_cache(maxsize=1)
def load_library() -> ctypes.CDLL:
    """Load the runtime library and check its layout version and sizes.

    Search order: ``$FLEXBEAM_RUNTIME``, the installed package folder, ``build/runtime``.

    Raises
    ------
    RuntimeError_
        If no library is found or its layout differs from this binding's.
    """
    tried = []
    for path in _candidates():
        tried.append(str(path))
        if path.is_file():
            lib = ctypes.CDLL(str(path))
            break
    else:
        raise RuntimeError_("flexbeam C runtime not found (tried: " + ", ".join(tried)
                            + "); reinstall the package: pip install .")
    _declare(lib)
    version = lib.flexbeam_layout_info(0)
    if version != LAYOUT_VERSION:
        raise RuntimeError_(f"runtime layout version {version} != binding's {LAYOUT_VERSION}")
    if lib.flexbeam_layout_info(1) != MAX_STATES:
        raise RuntimeError_("runtime FLEXBEAM_MAX_STATES differs from the binding's")
    _check_structs(lib)
    return lib


_dp = ctypes.POINTER(ctypes.c_double)


def _declare(lib: ctypes.CDLL) -> None:
    lib.flexbeam_layout_info.argtypes = [ctypes.c_int]
    lib.flexbeam_layout_info.restype = ctypes.c_long
    lib.flexbeam_saturate.argtypes = [ctypes.c_double, ctypes.c_double]
    lib.flexbeam_saturate.restype = ctypes.c_double
    lib.flexbeam_propagate.argtypes = [ctypes.c_int, _dp, _dp, ctypes.c_double, _dp]
    lib.flexbeam_propagate.restype = ctypes.c_int


def _check_structs(lib: ctypes.CDLL) -> None:
    """Compare ctypes struct sizes/offsets with the C compiler's (filled as structs are added)."""
    return None


def as_c_double_array(a) -> tuple[np.ndarray, ctypes.POINTER]:
    """Contiguous float64 copy of ``a`` and a ``double*`` to it (keep the array alive)."""
    arr = np.ascontiguousarray(a, dtype=np.float64)
    return arr, arr.ctypes.data_as(_dp)


def saturate(u: float, u_max: float) -> float:
    """S(u) of (2), computed by the C runtime."""
    return float(load_library().flexbeam_saturate(float(u), float(u_max)))


def propagate(Ad, Bd, u: float, x) -> np.ndarray:
    """One ZOH step ``Ad x + Bd u`` computed by the C runtime; returns the new state.

    Raises
    ------
    RuntimeError_
        If the state dimension is outside ``1..MAX_STATES``.
    """
    x_arr, xp = as_c_double_array(np.array(x, dtype=float).ravel())
    n = x_arr.size
    Ad_arr, Adp = as_c_double_array(np.asarray(Ad).reshape(n, n))
    Bd_arr, Bdp = as_c_double_array(np.asarray(Bd).ravel())
    if Bd_arr.size != n:
        raise ValueError(f"Bd has {Bd_arr.size} entries, expected {n}")
    status = load_library().flexbeam_propagate(n, Adp, Bdp, float(u), xp)
    if status == _STATUS_BAD_SIZE:
        raise RuntimeError_(f"state dimension n = {n}: must be in 1..{MAX_STATES}")
    return x_arr
