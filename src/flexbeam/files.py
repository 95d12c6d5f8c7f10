"""Outputs written atomically: a temporary file in the same folder, renamed over the target."""

from __future__ import annotations

import os
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_write", "check_writable_folder", "deferred_interrupt"]


@contextmanager
def atomic_write(path: str | Path, mode: str = "w", *, newline: str | None = None,
                 encoding: str | None = None):
    """Open a temporary file beside ``path`` for writing; on a clean exit it is flushed, synced
    and renamed over ``path`` (``os.replace``, atomic on POSIX), so a reader sees either the
    old file or the complete new one, never a part. On an exception (Ctrl-C included) the
    temporary file is removed and ``path`` is left as it was.

    Parameters
    ----------
    path : str or Path
    mode : {"w", "wb"}
    newline, encoding : as :func:`open` (text mode only; ``encoding`` defaults to UTF-8).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode = {mode!r}: must be 'w' or 'wb'")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        if mode == "w":
            fh = os.fdopen(fd, "w", newline=newline, encoding=encoding or "utf-8")
        else:
            fh = os.fdopen(fd, "wb")
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def check_writable_folder(folder: str | Path, option: str) -> Path:
    """Check, before any computation, that ``folder`` is (or can be made) a writable folder.

    Raises
    ------
    ValueError
        ``"{option} = {folder}: ..."`` when it is a file, or cannot be created or written.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{option} = {str(folder)!r}: is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{option} = {str(folder)!r}: cannot be created ({exc.strerror})") \
            from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{option} = {str(folder)!r}: is not writable")
    return folder


@contextmanager
def deferred_interrupt():
    """Hold Ctrl-C (SIGINT) while a group of files is written, and deliver it afterwards as
    ``KeyboardInterrupt``: the group is then complete or, if the writing itself failed, its
    manifest absent. Outside the main thread it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    old = signal.signal(signal.SIGINT, lambda *a: caught.append(a))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if caught:
        raise KeyboardInterrupt
