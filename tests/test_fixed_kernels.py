"""The C loops' fixed-size kernels against the generic bodies on the shipped config: the same runs, bit for bit."""

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from flexbeam import runtime
from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1

RUNTIME = Path(__file__).resolve().parents[1] / "runtime"
CC = os.environ.get("CC", "cc")


@pytest.fixture(scope="module")
def generic_library(tmp_path_factory):
    """The runtime built with ``-DFLEXBEAM_GENERIC_KERNELS_ONLY=1``: every loop, the filter
    and the reference step at the parameters' sizes, never the fixed-size kernels."""
    # the package's own build needs the compiler, so its absence is a failure, not a skip
    assert shutil.which(CC) is not None, f"no C compiler: CC = {CC!r} is not on PATH"
    out = tmp_path_factory.mktemp("generic") / "libflexbeam_generic.so"
    sources = [str(RUNTIME / "src" / f"{f}.c") for f in
               ("propagate", "inner", "locate", "controller", "status", "sim", "layout")]
    subprocess.run([CC, "-std=c99", "-O3", "-fPIC", "-shared",
                    "-DFLEXBEAM_GENERIC_KERNELS_ONLY=1", "-I", str(RUNTIME / "include"),
                    *sources, "-lm", "-o", str(out)], check=True)
    lib = ctypes.CDLL(str(out))
    runtime._declare(lib)
    return lib


def test_the_fixed_kernels_run_the_shipped_config_as_the_generic_bodies(hiwin, generic_library,
                                                                         monkeypatch):
    """configs/hiwin.toml (3-mode truth, one-mode law, 9-state filter: the sizes of the
    fixed kernels) with its quantum, noise and friction: C1 and the C loops of C2, C3 and C4
    give the same log, every column, whether the library runs its fixed-size kernels (the
    installed one) or the generic bodies (the same sources built without them)."""
    from flexbeam.baselines import BASELINES
    from flexbeam.inner.design import design_inner
    from flexbeam.simulation.run import simulate_baseline

    design = design_inner(hiwin)
    kw = dict(duration=2.0, target=parse_target("square:0,0.4@1"), design=design,
              disturbance=parse_disturbance("sine:1.5@3", hiwin.disturbance_bound))
    assert design.estimator is not None and design.estimator.A.shape == (9, 9)
    assert hiwin.simulation.truth_modes == 3 and hiwin.modes == 1

    def runs():
        out = {"c1": simulate_c1(hiwin, **kw).log}
        for name in ("c2", "c3", "c4"):
            out[name] = simulate_baseline(hiwin, BASELINES[name](), engine="c", **kw).log
        return out

    fixed = runs()
    monkeypatch.setattr(runtime, "load_library", lambda: generic_library)
    generic = runs()
    for name, log in fixed.items():
        assert np.all(np.isfinite(log["u"])), name
        for key in log:
            np.testing.assert_array_equal(log[key], generic[name][key], err_msg=f"{name} {key}")
