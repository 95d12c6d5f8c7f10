"""A persistent cache of deterministic results, keyed on their exact inputs and on the code that computes them."""

from __future__ import annotations

import hashlib
import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_folder", "cached_arrays", "distribution_version", "CACHE_ENV"]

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


@lru_cache(maxsize=None)
def distribution_version(name: str) -> str:
    """``importlib.metadata.version(name)``, read once per process from the distribution's
    ``.dist-info/METADATA`` on ``sys.path`` without importing :mod:`importlib.metadata`.

    That import (``email``, ``zipfile``, ``csv``, ...) cost 21-52 ms of a 0.45 s
    ``flexbeam simulate``, which keys its prepared plans on DAQP's version (a module without
    ``__version__``; docs/paper-notes.md N39, session 13). The search is importlib.metadata's:
    the ``sys.path`` entries in order, in each the directory entries in ``os.listdir`` order
    whose name before the first ``-`` equals ``name`` normalised (runs of ``-_.`` as ``_``,
    lower case), the ``Version`` field of the first one's headers. Anything else (an
    ``.egg-info``, a zip entry, no ``Version`` line, no such distribution) is handed to
    importlib.metadata itself, which also raises its ``PackageNotFoundError``.
    """
    want = _normalised(name)
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for n in names:
            stem, dot, kind = n.lower().rpartition(".")
            if kind not in ("dist-info", "egg-info") or not dot:
                continue
            if _normalised(stem.partition("-")[0]) != want:
                continue
            if kind == "dist-info":
                version = _metadata_version(os.path.join(entry or ".", n, "METADATA"))
                if version is not None:
                    return version
            break                            # the first match is the distribution
        else:
            continue
        break
    from importlib.metadata import version as metadata_version

    return metadata_version(name)


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def _metadata_version(path: str) -> str | None:
    """The ``Version`` header of a METADATA file as :mod:`email` reads it (the value after
    the colon without its leading blanks and line end); None when the file is unreadable,
    has no such header or continues it on the next line."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            lines = iter(f)
            for line in lines:
                if line in ("\n", "\r\n"):       # the end of the headers
                    return None
                key, colon, value = line.partition(":")
                if colon and key.lower() == "version":
                    following = next(lines, "")
                    if following[:1] in (" ", "\t"):
                        return None
                    return value.lstrip(" \t").rstrip("\r\n")
    except (OSError, UnicodeDecodeError):
        return None
    return None
