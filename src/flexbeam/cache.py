"""A persistent cache of deterministic results, keyed on their exact inputs and on the code that computes them."""

from __future__ import annotations

import hashlib
import os
import re
import sys
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_folder", "cached_arrays", "distribution_version", "module_build",
           "module_file", "dist_info_beside", "CACHE_ENV"]

#: Environment variable: the cache folder, or ``off`` (also ``0``, empty) for no cache.
CACHE_ENV = "FLEXBEAM_CACHE"


def cache_folder() -> Path | None:
    """``$FLEXBEAM_CACHE``, else ``$XDG_CACHE_HOME/flexbeam`` (``~/.cache/flexbeam``); None
    when the variable says ``off``."""
    env = os.environ.get(CACHE_ENV)
    key = (env, os.environ.get("XDG_CACHE_HOME"), os.environ.get("HOME"))
    if key not in _FOLDERS:                   # remembered for the variables' values
        if env is not None:
            folder = (None if env.strip().lower() in ("", "0", "off", "no", "false")
                      else Path(env))
        else:
            base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
            folder = Path(base) / "flexbeam"
        _FOLDERS[key] = folder
    return _FOLDERS[key]


_FOLDERS: dict = {}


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


def key_digest(parts: tuple) -> str:
    """The SHA-256 (hex) of ``parts`` as :func:`cached_arrays` hashes a key (arrays by dtype,
    shape and bytes, other values by their ``repr``) with numpy's version: a fingerprint of
    the data a cached value was made from."""
    return _digest(parts, ())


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
    writes are atomic, and a process that misses an entry that another one is computing waits
    for it and reads it (a lock per entry, :func:`_entry_lock`); a folder that cannot be
    written leaves the value uncached. The file
    holds each value as :func:`numpy.savez` and :func:`numpy.load` would give it back (its
    dtype, shape, memory order and bytes; other values through :func:`numpy.asanyarray`), in
    a plain layout that is read in one call (:func:`write_arrays`, :func:`read_arrays`).

    ``memo``: also keep the value in this process, by file name, and hand out copies of its
    arrays: a later call with the same key and code reads neither the file nor its arrays
    (a value that many runs of one process read, as the prepared plans of a benchmark's
    repeated run). The file itself is not read again, so a later change to it is not seen.
    """
    folder = cache_folder()
    if folder is None:
        return compute()
    path = folder / namespace / (_digest(key, sources) + SUFFIX)
    if memo and str(path) in _MEMO:
        return _copied(_MEMO[str(path)])
    try:
        value = read_arrays(path)
        if memo:
            _remember(str(path), value)
        return value
    except (OSError, ValueError):
        pass
    with _entry_lock(folder, namespace, path.name):
        try:                             # another process computed it while this one waited
            value = read_arrays(path)
        except (OSError, ValueError):
            value = None
        if value is None:
            value = compute()
            _write(path, value)
    if memo:
        _remember(str(path), value)
    return value


def _write(path: Path, value: dict) -> None:
    try:
        data = write_arrays(value)
    except ValueError:                   # an object array: not kept (as np.load refused it)
        return
    try:
        from .files import atomic_write

        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, "wb") as fh:
            fh.write(data)
    except OSError:
        pass


@contextmanager
def _entry_lock(folder: Path, namespace: str, name: str):
    """An exclusive lock of one entry while it is computed and written (``flock`` on
    ``folder/.locks/namespace-name``): a second process that misses the same entry waits,
    then reads it, instead of computing it too (the suite's xdist workers share one folder).
    Without ``fcntl`` or a writable folder there is no lock: both compute, and the atomic
    writes still leave one whole file. The lock is held while ``compute`` runs, so a
    ``compute`` may call :func:`cached_arrays` for other entries, but two computations that
    each need the entry the other is computing would wait for each other: nothing in flexbeam
    nests its entries that way (each entry's inputs are computed before it).

    The lock file is removed when the entry is done, still under the lock: a process
    waiting on it then holds a lock of a removed file and one arriving later makes a new
    one, and both find the entry written (it is written before the removal), so no lock
    file stays behind and no entry is computed twice while its first computation writes."""
    try:
        import fcntl

        locks = folder / ".locks"
        locks.mkdir(parents=True, exist_ok=True)
        lock = locks / f"{namespace}-{name}"
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError:                  # a file system without locks
            pass
        yield
    finally:
        try:
            os.unlink(lock)
        except OSError:
            pass
        os.close(fd)                     # releases the lock


#: The cache files' name ending and first bytes (the layout of :func:`write_arrays`).
SUFFIX = ".arrays"
_MAGIC = b"flexbeam-arrays 1\n"
_ALIGN = 64


def write_arrays(value: dict) -> bytes:
    """The bytes of a cache file holding ``value`` (names to arrays or scalars).

    The layout: :data:`_MAGIC`, the length of a JSON header as 8 little-endian bytes, the
    header (per name: dtype string, shape, Fortran order, offset, byte count), then each
    array's bytes at its offset (a multiple of 64), in the order :func:`numpy.save` writes
    them (Fortran order for an array that is only Fortran-contiguous, else C order).

    Raises
    ------
    ValueError
        For a value whose dtype holds objects or fields (``numpy.load(allow_pickle=False)``
        could not have read it back either).
    """
    import json

    entries, blobs, offset = [], [], 0
    for name, v in value.items():
        a = np.asanyarray(v)
        if a.dtype.hasobject or a.dtype.fields is not None or a.dtype.subdtype is not None:
            raise ValueError(f"value[{name!r}]: dtype {a.dtype} cannot be stored")
        fortran = bool(a.flags.f_contiguous and not a.flags.c_contiguous)
        blob = a.tobytes("F" if fortran else "C")
        entries.append([str(name), a.dtype.str, list(a.shape), fortran, offset, len(blob)])
        blobs.append(blob + b"\0" * (-len(blob) % _ALIGN))
        offset += len(blobs[-1])
    header = json.dumps(entries).encode()
    start = len(_MAGIC) + 8 + len(header)
    pad = -start % _ALIGN
    return b"".join([_MAGIC, (len(header) + pad).to_bytes(8, "little"), header, b" " * pad]
                    + blobs)


def read_arrays(path) -> dict:
    """The value of a file written from :func:`write_arrays`' bytes: arrays of the stored
    dtype, shape and memory order (writable, over one buffer read in one call).

    Raises
    ------
    OSError
        When the file cannot be read.
    ValueError
        When it is not such a file or is cut short.
    """
    import json

    with open(path, "rb") as f:
        buf = bytearray(f.read())
    n = len(_MAGIC)
    if buf[:n] != _MAGIC or len(buf) < n + 8:
        raise ValueError(f"{path}: not a flexbeam cache file")
    size = int.from_bytes(buf[n:n + 8], "little")
    start = n + 8 + size
    try:
        entries = json.loads(bytes(buf[n + 8:start]))
        value = {}
        for name, dtype, shape, fortran, offset, count in entries:
            dt = np.dtype(dtype)
            if dt.hasobject or start + offset + count > len(buf):
                raise ValueError(f"{path}: entry {name!r} out of the file")
            shape = tuple(int(k) for k in shape)
            a = np.frombuffer(buf, dtype=dt, count=count // dt.itemsize if dt.itemsize else 0,
                              offset=start + offset)
            value[name] = (a.reshape(shape[::-1]).T if fortran else a.reshape(shape))
    except (TypeError, KeyError, IndexError, AttributeError) as exc:
        raise ValueError(f"{path}: not a flexbeam cache file ({exc})") from None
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


def module_build(name: str) -> str:
    """The build of the compiled module ``name`` in use: its distribution's version and a
    digest of the module's file, ``"0.11.0+3f2a..."``.

    The version is that of the ``.dist-info`` beside the module's file
    (:func:`dist_info_beside`), else :func:`distribution_version`'s. Two builds of one
    version need not give the same bits: DAQP's wheel and a build of
    its source for this CPU (``make native-daqp``) give plans that agree to 1e-12 V but not
    bit for bit (docs/paper-notes.md N47, session 19). So what a solver computed is keyed
    on its build, not on its version alone. The module is the one imported as ``name``
    (``sys.modules``), else the one an import would load. The digest (SHA-256, first 16
    hex digits) is of the file's size, its modification time and its first and last 64 KiB:
    0.1 ms, where hashing DAQP's whole 3.9 MB file took 5.8 ms of a 0.22 s ``flexbeam
    simulate``. Another build has other bytes there (and an installed file a new time); a
    reinstall of the same build is a new time too, which only makes a cache miss once.
    """
    path = module_file(name)
    if path is None:
        raise ModuleNotFoundError(f"no module named {name!r}")
    path = os.path.realpath(path)
    st = os.stat(path)             # a write changes the status time: looked up again
    return _build_of(name, path, st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


@lru_cache(maxsize=None)
def _build_of(name: str, path: str, size: int, mtime_ns: int, ctime_ns: int,
              inode: int) -> str:
    """:func:`module_build` of a file in this state, once a process (a lookup of the
    metadata beside it and its digest cost 0.3 ms, which a campaign case paid at every
    prepared run)."""
    info = dist_info_beside(path, name)
    version = None if info is None else _metadata_version(os.path.join(info, "METADATA"))
    return f"{version or distribution_version(name)}+{_head_tail_digest(path, size, mtime_ns)}"


def module_file(name: str) -> str | None:
    """The file of the module ``name`` in use: the imported one's (``sys.modules``), else the
    one an import would load; None when there is none."""
    path = getattr(sys.modules.get(name), "__file__", None)
    if path is None:
        from importlib.util import find_spec

        spec = find_spec(name)
        path = None if spec is None else spec.origin
    return path


def dist_info_beside(path: str, name: str) -> str | None:
    """The ``.dist-info`` folder of distribution ``name`` in the folder of the module file
    ``path`` (where pip installs both, also with ``--target``), or None: the metadata of
    the build in use, not of the first distribution of that name on ``sys.path``."""
    folder = os.path.dirname(os.path.abspath(path))
    want = _normalised(name)
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return None
    for n in names:
        stem, dot, kind = n.lower().rpartition(".")
        if dot and kind == "dist-info" and _normalised(stem.partition("-")[0]) == want:
            return os.path.join(folder, n)
    return None


def _file_digest(path: str) -> str:
    """The digest part of :func:`module_build` for the file ``path``, read now."""
    st = os.stat(path)
    return _head_tail_digest(path, st.st_size, st.st_mtime_ns)


def _head_tail_digest(path: str, size: int, mtime_ns: int, part: int = 65536) -> str:
    h = hashlib.sha256(f"{size} {mtime_ns}".encode())
    with open(path, "rb") as f:
        h.update(f.read(part))
        if size > part:
            f.seek(max(part, size - part))
            h.update(f.read(part))
    return h.hexdigest()[:16]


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
