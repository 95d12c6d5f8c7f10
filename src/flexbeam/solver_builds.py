"""DAQP builds side by side: a build of DAQP's source for this CPU, loaded beside the installed one."""

from __future__ import annotations

import importlib.util
import sys
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType

__all__ = ["load_daqp", "using_daqp"]


def load_daqp(folder) -> ModuleType:
    """The DAQP extension module in ``folder`` (a ``pip install --target`` of DAQP, as
    ``make build/daqp-native/.stamp`` makes one), loaded without replacing the installed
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
    found = sorted(folder.glob("daqp.*.so")) + sorted(folder.glob("daqp.*.pyd"))
    if not found:
        raise FileNotFoundError(f"folder = {str(folder)!r}: no DAQP extension module "
                                "(daqp.*.so) in it; make it with `make build/daqp-native/.stamp`")
    before = sys.modules.get("daqp")
    try:                     # loading an extension may register it as ``daqp``: undone below
        spec = importlib.util.spec_from_file_location("daqp", found[0])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        if before is None:
            sys.modules.pop("daqp", None)
        else:
            sys.modules["daqp"] = before
    return module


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
        if before is None:
            sys.modules.pop("daqp", None)
        else:
            sys.modules["daqp"] = before
