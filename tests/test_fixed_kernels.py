"""The C loops' fixed-size kernels and the Youla filter's block step against the generic bodies and the dense product on the shipped config: the same runs, bit for bit."""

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
    and the reference step at the parameters' sizes, never the fixed-size kernels, and the
    Youla filter's state step as the dense product over all of QA."""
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
    """configs/hiwin-switching.toml (3-mode truth, one-mode law, 9-state filter: the sizes of the
    fixed kernels) with its quantum, noise and friction: C1 and the C loops of C2, C3 and C4
    give the same log, every column byte for byte, whether the library runs its fixed-size
    kernels (the installed one) or the generic bodies (the same sources built without
    them)."""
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
            assert log[key].tobytes() == generic[name][key].tobytes(), f"{name} {key}"


def test_the_youla_block_step_runs_the_default_config_as_the_dense_product(generic_library,
                                                                           monkeypatch):
    """configs/hiwin.toml, the certified default (an LQG law on the 9-state filter with a
    111-state Youla filter: 84 diagonal blocks of QA, 1 x 1 and 2 x 2): 2 s of C1 with its
    quantum, noise and friction and a sine disturbance give the same log, every column byte
    for byte, with the block step (the installed library) and with the dense product over
    all of QA (the generic build), and the same Youla state at the end."""
    from flexbeam import load_config
    from flexbeam.inner.design import design_inner

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin.toml")
    design = design_inner(cfg)
    q = design.estimator.youla
    assert q is not None and q.n == 111
    blocks = runtime.youla_blocks(q.A)
    per_input = len(cfg.inner.youla_corners) + len(cfg.inner.youla_resonances)
    assert len(blocks) - 1 == 3 * per_input == 84 and set(np.diff(blocks)) == {1, 2}
    assert runtime.estimator_params(design.estimator).nq_blocks == 84
    kw = dict(duration=2.0, target=parse_target("square:0,0.4@1"), design=design,
              disturbance=parse_disturbance("sine:1.5@3", cfg.disturbance_bound))
    fixed = simulate_c1(cfg, **kw).log
    monkeypatch.setattr(runtime, "load_library", lambda: generic_library)
    generic = simulate_c1(cfg, **kw).log
    assert np.all(np.isfinite(fixed["u"])) and np.ptp(fixed["u"]) > 0.1
    for key in fixed:
        assert fixed[key].tobytes() == generic[key].tobytes(), key


def test_youla_blocks_are_the_finest_diagonal_blocks_and_c_checks_them():
    """``runtime.youla_blocks`` splits a matrix where nothing crosses the split (either
    side of the diagonal, zeros of both signs), one block for a dense matrix; and
    ``flexbeam_youla_blocks_check`` refuses bounds that leave a nonzero outside."""
    from scipy.linalg import block_diag

    rng = np.random.default_rng(4)
    for _ in range(50):
        sizes = rng.integers(1, 5, size=rng.integers(1, 12))
        A = block_diag(*[rng.standard_normal((k, k)) for k in sizes])
        A[A == 0.0] = rng.choice([0.0, -0.0], size=int(np.sum(A == 0.0)))
        got = runtime.youla_blocks(A)
        assert got.dtype == np.intc
        np.testing.assert_array_equal(got, np.r_[0, np.cumsum(sizes)])
    A = np.diag([0.5, 0.6, 0.7])
    np.testing.assert_array_equal(runtime.youla_blocks(A), [0, 1, 2, 3])
    A[2, 0] = 1e-300                  # below the diagonal: the three states are one block
    np.testing.assert_array_equal(runtime.youla_blocks(A), [0, 3])
    A = np.diag([0.5, 0.6, 0.7])
    A[0, 1] = -1.0
    np.testing.assert_array_equal(runtime.youla_blocks(A), [0, 2, 3])
    np.testing.assert_array_equal(runtime.youla_blocks(np.zeros((0, 0))), [0])

    lib = runtime.load_library()
    ep = runtime.EstimatorParams()
    QA = np.ascontiguousarray(A)
    ep.nq, ep.QA = 3, QA.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    for bounds, status in (([0, 2, 3], 0), ([0, 3], 0), ([0, 1, 2, 3], 64), ([0, 1, 3], 64),
                           ([0, 2, 2, 3], 1), ([0, 2], 1)):
        b = np.asarray(bounds, dtype=np.intc)
        ep.nq_blocks, ep.QA_blocks = len(b) - 1, b.ctypes.data_as(ctypes.POINTER(ctypes.c_int))
        assert lib.flexbeam_youla_blocks_check(ctypes.byref(ep)) == status, bounds
