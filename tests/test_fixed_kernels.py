"""The C loops' fixed-size kernels and the Youla filter's block step against the generic bodies and the dense product on the shipped config (the same runs, bit for bit), and the Youla output's eight lanes against their definition and the earlier order."""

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


def _build(folder: Path, name: str, *flags: str) -> ctypes.CDLL:
    """The runtime's sources built as the shared library ``name`` with ``flags``."""
    # the package's own build needs the compiler, so its absence is a failure, not a skip
    assert shutil.which(CC) is not None, f"no C compiler: CC = {CC!r} is not on PATH"
    out = folder / name
    sources = [str(RUNTIME / "src" / f"{f}.c") for f in
               ("propagate", "inner", "locate", "controller", "status", "sim", "layout")]
    subprocess.run([CC, "-std=c99", "-O3", "-fPIC", "-shared", *flags, "-I",
                    str(RUNTIME / "include"), *sources, "-lm", "-o", str(out)], check=True)
    lib = ctypes.CDLL(str(out))
    runtime._declare(lib)
    return lib


@pytest.fixture(scope="module")
def generic_library(tmp_path_factory):
    """The runtime built with ``-DFLEXBEAM_GENERIC_KERNELS_ONLY=1``: every loop, the filter
    and the reference step at the parameters' sizes, never the fixed-size kernels, and the
    Youla filter's state step as the dense product over all of QA."""
    return _build(tmp_path_factory.mktemp("generic"), "libflexbeam_generic.so",
                  "-DFLEXBEAM_GENERIC_KERNELS_ONLY=1")


@pytest.fixture(scope="module")
def baseline_library(tmp_path_factory):
    """The runtime built without ``FLEXBEAM_CLONES``, as a target builds it: the vector
    kernels for the baseline instruction set only (the installed library picks AVX2 where
    the CPU has it)."""
    return _build(tmp_path_factory.mktemp("baseline"), "libflexbeam_baseline.so")


@pytest.fixture(scope="module")
def sequential_library(tmp_path_factory):
    """The runtime built with ``-DFLEXBEAM_YOULA_SEQUENTIAL=1``: the Youla output's
    ``QC xq`` summed with i rising, as earlier versions did (one chain of nq additions)."""
    return _build(tmp_path_factory.mktemp("sequential"), "libflexbeam_sequential.so",
                  "-DFLEXBEAM_YOULA_SEQUENTIAL=1")


@pytest.fixture(scope="module")
def default_design():
    from flexbeam import load_config
    from flexbeam.inner.design import design_inner

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin.toml")
    return cfg, design_inner(cfg)


def _lanes(products) -> float:
    """``sum(products)`` in the Youla output's order (flexbeam.h): lane l sums the products
    l, l + 8, ... from +0.0, then ((s0 + s4) + (s1 + s5)) + ((s2 + s6) + (s3 + s7))."""
    s = [0.0] * 8
    for i, v in enumerate(products):
        s[i % 8] += float(v)
    return ((s[0] + s[4]) + (s[1] + s[5])) + ((s[2] + s[6]) + (s[3] + s[7]))


def test_the_youla_output_is_summed_in_eight_lanes(default_design):
    """One step of the C law on the default's filter from a zero estimate, zero measurement,
    reference and u_r gives u = r = QC xq exactly (every other term is a zero): for 60 seeded
    Youla states of spread magnitudes, u has the bits of the eight-lane sum of the products,
    and differs from the sum with i rising in most of them (so the order is observed), by
    at most nq eps sum |QC_i xq_i|."""
    from flexbeam.inner.law import law_parameters

    _, design = default_design
    est = design.estimator
    q = est.youla
    p = law_parameters(design)
    rng = np.random.default_rng(16)
    differs = 0
    for _ in range(60):
        xi = rng.normal(size=q.n) * 10.0 ** rng.uniform(-4, 4, size=q.n)
        law = runtime.EstimatedInnerLaw(p, est, np.zeros(est.n), youla_state=xi)
        u, status = law.step([0.0, 0.0], np.zeros(p.n), 0.0)
        products = q.C * xi
        want = _lanes(products)
        assert np.float64(u).tobytes() == np.float64(want).tobytes(), (u, want)
        sequential = 0.0
        for v in products:
            sequential += float(v)
        differs += sequential != want
        assert abs(sequential - want) <= q.n * np.finfo(float).eps * np.sum(np.abs(products))
    assert differs >= 30, differs


def test_the_lanes_keep_the_default_run_within_the_sensor_quantum(default_design,
                                                                  sequential_library,
                                                                  monkeypatch):
    """The arithmetic-order change of issue 16 (the Youla output in eight lanes): 3 s of C1 on
    configs/hiwin.toml with its quantum, noise and friction, a sine disturbance and a square
    wave, against the same run with the earlier order (i rising, the sequential build). The
    statuses are the same at every sample, and the true positions and the deflection rate
    stay within one sensor quantum of each other (measured: 1e-12 m; 4.3e-12 m over the
    30 s demo run), while the logs do differ (the order is not the earlier one)."""
    cfg, design = default_design
    kw = dict(duration=3.0, target=parse_target("square:0,0.4@1"), design=design,
              disturbance=parse_disturbance("sine:1.5@3", cfg.disturbance_bound))
    lanes = simulate_c1(cfg, **kw).log
    monkeypatch.setattr(runtime, "load_library", lambda: sequential_library)
    earlier = simulate_c1(cfg, **kw).log
    quantum = cfg.simulation.sensor_resolution
    assert quantum > 0
    assert np.array_equal(lanes["status"], earlier["status"])
    assert lanes["u"].tobytes() != earlier["u"].tobytes()
    for key in ("tip_position", "tip_deflection", "base_position"):
        assert np.max(np.abs(lanes[key] - earlier[key])) < quantum, key
    # the rate's quantum: a quantum of position over one sample, as the differenced sensor's
    assert np.max(np.abs(lanes["tip_deflection_rate"] - earlier["tip_deflection_rate"])) \
        < quantum * cfg.inner.sample_rate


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
                                                                           baseline_library,
                                                                           monkeypatch):
    """configs/hiwin.toml, the certified default (an LQG law on the 9-state filter with a
    111-state Youla filter: 84 diagonal blocks of QA, 1 x 1 and 2 x 2): 2 s of C1 with its
    quantum, noise and friction and a sine disturbance give the same log, every column byte
    for byte, with the band step (the installed library, in AVX2 lanes where the CPU has
    them, and the baseline build), with the block step (no bands) and with the dense
    product over all of QA (the generic build)."""
    from flexbeam import load_config
    from flexbeam.inner.design import design_inner

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin.toml")
    design = design_inner(cfg)
    q = design.estimator.youla
    assert q is not None and q.n == 111
    blocks = runtime.youla_blocks(q.A)
    per_input = len(cfg.inner.youla_corners) + len(cfg.inner.youla_resonances)
    assert len(blocks) - 1 == 3 * per_input == 84 and set(np.diff(blocks)) == {1, 2}
    ep = runtime.estimator_params(design.estimator)
    assert ep.nq_blocks == 84 and bool(ep.QA_bands)
    kw = dict(duration=2.0, target=parse_target("square:0,0.4@1"), design=design,
              disturbance=parse_disturbance("sine:1.5@3", cfg.disturbance_bound))
    runs = {"bands": simulate_c1(cfg, **kw).log}
    with monkeypatch.context() as m:
        m.setattr(runtime, "load_library", lambda: baseline_library)
        runs["bands, baseline build"] = simulate_c1(cfg, **kw).log
    with monkeypatch.context() as m:
        m.setattr(runtime, "youla_bands", lambda A, B, blocks: None)
        m.setattr(runtime, "_ESTIMATOR_STRUCTS", {})       # the fast loops' structs anew
        assert not runtime.estimator_params(design.estimator).QA_bands
        runs["blocks"] = simulate_c1(cfg, **kw).log
    monkeypatch.setattr(runtime, "load_library", lambda: generic_library)
    generic = simulate_c1(cfg, **kw).log
    assert np.all(np.isfinite(generic["u"])) and np.ptp(generic["u"]) > 0.1
    for name, log in runs.items():
        for key in log:
            assert log[key].tobytes() == generic[key].tobytes(), (name, key)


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


def test_youla_bands_hold_the_blocks_diagonals_and_c_checks_them():
    """``runtime.youla_bands`` of random filters with blocks of 1 and 2 states (zeros of
    both signs inside): the sub-, main and super-diagonal within each block, 0 outside, and
    QB's columns; ``None`` with a larger block. ``flexbeam_youla_blocks_check`` accepts them,
    and refuses a band entry that is not QA's or QB's (BAD_PARAMS) and bands beside a block
    of 3 (BAD_SIZE)."""
    from scipy.linalg import block_diag

    lib = runtime.load_library()
    rng = np.random.default_rng(5)
    for trial in range(40):
        sizes = rng.integers(1, 3, size=rng.integers(1, 15))
        A = block_diag(*[rng.standard_normal((k, k)) for k in sizes])
        A[rng.random(A.shape) < 0.1] = 0.0          # zeros inside the blocks too
        A[A == 0.0] = rng.choice([0.0, -0.0], size=int(np.sum(A == 0.0)))
        nq = A.shape[0]
        B = rng.standard_normal((nq, 3)) * (rng.random((nq, 3)) < 0.5)
        blocks = np.r_[0, np.cumsum(sizes)].astype(np.intc)
        bands = runtime.youla_bands(A, B, blocks)
        assert bands.shape == (6, nq) and bands.flags.c_contiguous
        for i in range(nq):
            b = np.searchsorted(blocks, i, side="right") - 1
            lo, hi = blocks[b], blocks[b + 1]
            assert bands[0, i] == (A[i, i - 1] if i > lo else 0.0)
            assert bands[1, i] == A[i, i]
            assert bands[2, i] == (A[i, i + 1] if i + 1 < hi else 0.0)
        np.testing.assert_array_equal(bands[3:], B.T)
        ep = runtime.EstimatorParams()
        QA, QB = np.ascontiguousarray(A), np.ascontiguousarray(B)
        band = np.ascontiguousarray(bands)
        ep.nq, ep.nq_blocks = nq, len(blocks) - 1
        ep.QA = QA.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        ep.QB = QB.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        ep.QA_blocks = blocks.ctypes.data_as(ctypes.POINTER(ctypes.c_int))
        ep.QA_bands = band.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
        assert lib.flexbeam_youla_blocks_check(ctypes.byref(ep)) == 0, trial
        row, i = rng.integers(0, 6), rng.integers(0, nq)
        keep = band[row, i]
        band[row, i] = 1.0 if keep == 0.0 else keep * (1 + 2 ** -50)
        assert lib.flexbeam_youla_blocks_check(ctypes.byref(ep)) == 64, (trial, row, i)
        band[row, i] = keep
    A = block_diag(np.full((3, 3), 0.25), [[0.5]])
    assert runtime.youla_bands(A, np.ones((4, 3)), runtime.youla_blocks(A)) is None
    QA = np.ascontiguousarray(A)
    blocks = np.array([0, 3, 4], dtype=np.intc)
    band = np.zeros((6, 4))
    ep = runtime.EstimatorParams()
    ep.nq, ep.nq_blocks = 4, 2
    ep.QA = QA.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    ep.QB = band.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    ep.QA_blocks = blocks.ctypes.data_as(ctypes.POINTER(ctypes.c_int))
    ep.QA_bands = band.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
    assert lib.flexbeam_youla_blocks_check(ctypes.byref(ep)) == 1
