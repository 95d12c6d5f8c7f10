"""DAQP builds side by side: a build of DAQP's source for this CPU, loaded beside the installed one."""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

__all__ = ["load_daqp", "using_daqp", "daqp_build"]


def load_daqp(folder) -> ModuleType:
    """The DAQP extension module in ``folder`` (a ``pip install --target`` of DAQP, as
    ``make daqp-native-build`` makes one), loaded without replacing the installed
    ``daqp``.

    The planner imports ``daqp`` at each solve, so a module loaded here is used where
    :func:`using_daqp` puts it in place. For the bench and the tests that compare two builds
    in one process (docs/paper-notes.md N47, session 19); to use a native build everywhere,
    install it (``make native-daqp``).

    Raises
    ------
    FileNotFoundError
        ``folder`` holds no DAQP extension module.
    """
    folder = Path(folder)
    found = [folder / f"daqp{suffix}" for suffix in importlib.machinery.EXTENSION_SUFFIXES
             if (folder / f"daqp{suffix}").is_file()]       # this interpreter's ABI only
    if not found:
        raise FileNotFoundError(f"folder = {str(folder)!r}: no DAQP extension module of this "
                                "Python in it (daqp" + importlib.machinery.EXTENSION_SUFFIXES[0]
                                + "); make one with `make daqp-native-build`")
    before = sys.modules.get("daqp")
    try:                     # loading an extension may register it as ``daqp``: undone below
        spec = importlib.util.spec_from_file_location("daqp", found[0])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        _put_back(before)
    return module


def _put_back(before: ModuleType | None) -> None:
    """``sys.modules["daqp"]`` as it was (absent when it was)."""
    if before is None:
        sys.modules.pop("daqp", None)
    else:
        sys.modules["daqp"] = before


@contextmanager
def using_daqp(module: ModuleType):
    """Within the block, ``import daqp`` gives ``module`` (the planner's solves, its
    certificates, its cache keys: :func:`flexbeam.cache.module_build`); the module imported
    before is put back after."""
    before = sys.modules.get("daqp")
    sys.modules["daqp"] = module
    try:
        yield module
    finally:
        _put_back(before)


def daqp_build() -> str:
    """Which DAQP the planner uses, for timings to say: ``"DAQP 0.11.0, wheel
    (manylinux_2_17_x86_64)"`` for a wheel from the package index, ``"DAQP 0.11.0, built
    here (linux_x86_64)"`` for a build of its source on this machine (``make native-daqp``,
    or the build beside the wheel in :func:`using_daqp`). Read from the platform tag of the
    ``WHEEL`` file beside the module (a plain ``linux_*`` tag: built here; a ``manylinux``
    or ``musllinux`` one: the index's), without importing :mod:`importlib.metadata`; other
    platforms' tags are given as they are."""
    from .cache import _metadata_version, dist_info_beside, module_file

    path = module_file("daqp")
    if path is None:
        return "DAQP not installed"

    info = dist_info_beside(path, "daqp")
    if info is None:
        return f"DAQP (no metadata beside {path})"
    version = _metadata_version(os.path.join(info, "METADATA")) or "?"
    try:
        with open(os.path.join(info, "WHEEL"), encoding="utf-8") as f:
            tags = [line.split(":", 1)[1].strip() for line in f
                    if line.lower().startswith("tag:")]
    except OSError:
        tags = []
    platform = tags[0].split("-")[-1] if tags else "no tag"
    if "manylinux" in platform or "musllinux" in platform:
        return f"DAQP {version}, wheel ({platform})"
    if platform.startswith("linux_"):
        return f"DAQP {version}, built here ({platform})"
    return f"DAQP {version} ({platform})"
