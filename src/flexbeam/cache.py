"""A persistent cache of deterministic results, keyed on their exact inputs and on the code that computes them."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_folder", "cached_arrays", "CACHE_ENV"]

#: Environment variable: the cache folder, or ``off`` (also ``0``, empty) for no cache.
CACHE_ENV = "FLEXBEAM_CACHE"


def cache_folder() -> Path | None:
    """``$FLEXBEAM_CACHE``, else ``$XDG_CACHE_HOME/flexbeam`` (``~/.cache/flexbeam``); None
    when the variable says ``off``."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "no", "false") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "flexbeam"


def _digest(parts, sources) -> str:
    h = hashlib.sha256()
    h.update(np.__version__.encode())
    for src in sources:                       # the code that computes the value
        h.update(Path(src).read_bytes())
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(repr((p.dtype.str, p.shape)).encode())
            h.update(np.ascontiguousarray(p).tobytes())
        elif isinstance(p, bytes):
            h.update(p)
        else:
            h.update(repr(p).encode())        # repr of a float is exact
        h.update(b"\x00")
    return h.hexdigest()


#: Values kept in this process by ``cached_arrays(..., memo=True)``, by file (at most
#: ``_MEMO_SIZE``, the oldest dropped first).
_MEMO: dict[str, dict] = {}
_MEMO_SIZE = 16


def _copied(value: dict) -> dict:
    return {k: v.copy() if isinstance(v, np.ndarray) else v for k, v in value.items()}


def cached_arrays(namespace: str, key: tuple, sources: tuple, compute: Callable[[], dict],
                  memo: bool = False) -> dict:
    """``compute()`` (a dict of arrays and scalars), remembered on disk.

    The file name is the SHA-256 of ``key`` (arrays by dtype, shape and bytes, other values by
    ``repr``), the bytes of the ``sources`` files and numpy's version: a value is reused only
    for the same inputs and the same code. A missing, unreadable or foreign file is recomputed;
    writes are atomic; a folder that cannot be written leaves the value uncached.

    ``memo``: also keep the value in this process, by file name, and hand out copies of its
    arrays: a later call with the same key and code reads neither the file nor its arrays
    (a value that many runs of one process read, as the prepared plans of a benchmark's
    repeated run). The file itself is not read again, so a later change to it is not seen.
    """
    folder = cache_folder()
    if folder is None:
        return compute()
    path = folder / namespace / (_digest(key, sources) + ".npz")
    if memo and str(path) in _MEMO:
        return _copied(_MEMO[str(path)])
    try:
        with np.load(path, allow_pickle=False) as f:
            value = {k: f[k] for k in f.files}
        if memo:
            _remember(str(path), value)
        return value
    except (OSError, ValueError, KeyError, EOFError):
        pass
    value = compute()
    if memo:
        _remember(str(path), value)
    try:
        from .files import atomic_write

        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "wb") as fh:
            np.savez(fh, **value)
    except OSError:
        pass
    return value


def _remember(path: str, value: dict) -> None:
    while len(_MEMO) >= _MEMO_SIZE:
        del _MEMO[next(iter(_MEMO))]
    _MEMO[path] = _copied(value)
