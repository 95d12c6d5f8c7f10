"""The few scipy.linalg solvers a design needs, imported on first use and remembered on disk while scipy.linalg is not loaded."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

__all__ = ["expm", "solve_continuous_are", "solve_continuous_lyapunov", "solve_discrete_are",
           "solve_discrete_lyapunov", "linalg_call"]

#: The solvers :func:`linalg_call` accepts (names in ``scipy.linalg``).
SOLVERS = ("expm", "solve_continuous_are", "solve_continuous_lyapunov", "solve_discrete_are",
           "solve_discrete_lyapunov")


def linalg_call(name: str, *args: np.ndarray) -> np.ndarray:
    r"""``scipy.linalg.<name>(*args)``, bit for bit.

    Importing scipy.linalg costs 0.15 s (its array-API shim loads numpy.testing, numpy.f2py
    and the rest of numpy's lazy submodules), more than the rest of ``flexbeam simulate``'s
    work on a cached design (docs/paper-notes.md N39, session 10). So in a process that has
    not imported scipy.linalg yet, the result is read from the persistent cache
    (:func:`flexbeam.cache.cached_arrays`, namespace ``linalg``), keyed on ``name``, each
    argument's dtype, shape, memory order and bytes, scipy's and numpy's versions and this
    file; a miss imports scipy.linalg, computes and stores it, and so do the process's later
    calls. Once scipy.optimize is loaded (a campaign, a design search), or scipy.linalg was
    loaded by someone else (the tests), every call goes to scipy directly and nothing is
    stored: a campaign's many truth models are not kept. A solver's error (no stabilising solution, ...) propagates and is not stored.

    Parameters
    ----------
    name : str
        One of :data:`SOLVERS`.
    *args : ndarray
        The solver's positional arguments (arrays; their dtype is part of the key).
    """
    if name not in SOLVERS:
        raise ValueError(f"name = {name!r}: must be one of {SOLVERS}")
    arrays = tuple(np.asarray(a) for a in args)
    from .cache import cache_folder

    if ("scipy.optimize" in sys.modules or ("scipy.linalg" in sys.modules and not _FILLING)
            or cache_folder() is None):
        import scipy.linalg

        return getattr(scipy.linalg, name)(*arrays)
    return _cached_call(name, arrays)


#: True once a cache miss of this process imported scipy.linalg: the process's later calls
#: are stored too (until scipy.optimize is loaded), so one run fills the cache for the next.
_FILLING = False


def _cached_call(name: str, arrays: tuple) -> np.ndarray:
    """:func:`linalg_call` through the persistent cache (whether or not scipy.linalg is
    loaded: the tests call it directly)."""
    from .cache import cached_arrays, distribution_version

    # the memory order is part of the key: LAPACK may round differently on a transposed copy;
    # scipy's version without importing scipy (12-26 ms; docs/paper-notes.md N39, session 13)
    key = (name, distribution_version("scipy")) + tuple(
        x for a in arrays for x in (bool(a.flags.c_contiguous), bool(a.flags.f_contiguous), a))

    def compute():
        global _FILLING
        if "scipy.linalg" not in sys.modules:
            _FILLING = True
        import scipy.linalg

        return {"value": getattr(scipy.linalg, name)(*arrays)}

    return cached_arrays("linalg", key, (Path(__file__),), compute)["value"]


def expm(a: np.ndarray) -> np.ndarray:
    r"""The matrix exponential :math:`e^{A}` (``scipy.linalg.expm``; :func:`linalg_call`)."""
    return linalg_call("expm", a)


def solve_continuous_are(a, b, q, r) -> np.ndarray:
    r"""X of :math:`A^TX + XA - XBR^{-1}B^TX + Q = 0` (``scipy.linalg.solve_continuous_are``;
    :func:`linalg_call`)."""
    return linalg_call("solve_continuous_are", a, b, q, r)


def solve_continuous_lyapunov(a, q) -> np.ndarray:
    r"""X of :math:`AX + XA^H = Q` (``scipy.linalg.solve_continuous_lyapunov``;
    :func:`linalg_call`)."""
    return linalg_call("solve_continuous_lyapunov", a, q)


def solve_discrete_are(a, b, q, r) -> np.ndarray:
    r"""X of :math:`A^TXA - X - A^TXB(R + B^TXB)^{-1}B^TXA + Q = 0`
    (``scipy.linalg.solve_discrete_are``; :func:`linalg_call`)."""
    return linalg_call("solve_discrete_are", a, b, q, r)


def solve_discrete_lyapunov(a, q) -> np.ndarray:
    r"""X of :math:`AXA^H - X + Q = 0` (``scipy.linalg.solve_discrete_lyapunov``;
    :func:`linalg_call`)."""
    return linalg_call("solve_discrete_lyapunov", a, q)
