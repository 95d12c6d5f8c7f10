"""The scipy.linalg solvers through flexbeam.linalg: scipy's values bit for bit, from the persistent cache only for the same arguments (values, shape, memory order) and code."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from flexbeam import linalg


def _files(folder):
    return sorted(p.name for p in (folder / "linalg").iterdir()) if (folder / "linalg").exists() \
        else []


def test_each_solver_from_the_cache_is_scipys_value_bit_for_bit(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    rng = np.random.default_rng(4)
    A = rng.standard_normal((5, 5)) - 4 * np.eye(5)
    B = rng.standard_normal((5, 2))
    Q, R = np.eye(5), np.eye(2)
    Ad = 0.3 * rng.standard_normal((5, 5))
    cases = [("expm", (A * 0.01,)), ("solve_continuous_are", (A, B, Q, R)),
             ("solve_continuous_lyapunov", (A.T, -Q)), ("solve_discrete_are", (Ad.T, B, Q, R)),
             ("solve_discrete_lyapunov", (Ad.T, Q))]
    for n, (name, args) in enumerate(cases, start=1):
        want = getattr(scipy.linalg, name)(*args)
        first = linalg._cached_call(name, args)      # computed and written
        again = linalg._cached_call(name, args)      # read back
        assert len(_files(tmp_path)) == n
        np.testing.assert_array_equal(first, want)
        np.testing.assert_array_equal(again, want)
        assert again.dtype == want.dtype and again.shape == want.shape


def test_a_changed_argument_misses_the_cache(tmp_path, monkeypatch):
    """1 ulp in one entry, the same values in the other memory order, another shape or
    another solver: each is a new entry with its own (scipy's) value, never a stale one."""
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    M = np.array([[-1.0, 2.0, 0.0], [0.5, -3.0, 1.0], [0.0, 0.2, -0.7]])
    linalg._cached_call("expm", (M,))
    bumped = M.copy()
    bumped[1, 2] = np.nextafter(1.0, 2.0)
    for args in [(bumped,), (np.asfortranarray(M),), (M[:2, :2],)]:
        np.testing.assert_array_equal(linalg._cached_call("expm", args),
                                      scipy.linalg.expm(*args))
    np.testing.assert_array_equal(linalg._cached_call("solve_discrete_lyapunov",
                                                      (0.5 * M, np.eye(3))),
                                  scipy.linalg.solve_discrete_lyapunov(0.5 * M, np.eye(3)))
    assert len(_files(tmp_path)) == 5
    assert not np.array_equal(linalg._cached_call("expm", (bumped,)),
                              linalg._cached_call("expm", (M,)))


def test_a_solver_error_propagates_and_is_not_stored(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    A = np.eye(2)                                      # unstable, not stabilisable: no solution
    B = np.zeros((2, 1))
    with pytest.raises((ValueError, np.linalg.LinAlgError)):
        linalg._cached_call("solve_continuous_are", (A, B, np.eye(2), np.eye(1)))
    assert _files(tmp_path) == []
    with pytest.raises(ValueError, match="name = 'inv'"):
        linalg.linalg_call("inv", A)


def test_without_scipy_linalg_loaded_the_call_reads_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    M = np.array([[0.0, 1.0], [-4.0, -0.4]]) * 1e-3
    want = scipy.linalg.expm(M)
    linalg._cached_call("expm", (M,))
    path = tmp_path / "linalg" / _files(tmp_path)[0]
    stamp = path.stat().st_mtime_ns
    monkeypatch.delitem(sys.modules, "scipy.linalg")
    monkeypatch.delitem(sys.modules, "scipy.optimize", raising=False)   # loaded by others
    np.testing.assert_array_equal(linalg.expm(M), want)
    assert "scipy.linalg" not in sys.modules and path.stat().st_mtime_ns == stamp


_PROBE = r"""
import hashlib, json, sys
from flexbeam import load_config
from flexbeam.inner.design import design_inner
d = design_inner(load_config(sys.argv[1]))
e = d.estimator
parts = {"K": d.K, "P": d.P, "Ad": d.model.discretize(1e-3)[0]}
if e is not None:
    parts["L"], parts["A_est"] = e.L, e.A
print(json.dumps({"linalg": "scipy.linalg" in sys.modules,
                  **{k: hashlib.sha256(v.tobytes()).hexdigest() for k, v in parts.items()}}))
"""


def test_a_design_without_scipy_linalg_equals_the_design_with_it(tmp_path):
    """`flexbeam simulate`'s path: in a fresh process with the cache warm, the design of
    configs/hiwin-switching.toml (K, P, the ZOH, the Kalman filter) is computed without importing
    scipy.linalg, and equals, byte for byte, the design in a process that computes every
    solver (cache off) and the one that filled the cache."""
    cfg = str(Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml")

    def probe(cache):
        env = dict(os.environ, FLEXBEAM_CACHE=cache)
        out = subprocess.run([sys.executable, "-c", _PROBE, cfg], env=env, check=True,
                             capture_output=True, text=True).stdout
        return json.loads(out)

    plain = probe("off")
    cold = probe(str(tmp_path))                # computes the sampled check (scipy.optimize)
    warm = [probe(str(tmp_path))]
    while warm[-1]["linalg"] and len(warm) < 4:   # each run's first miss (the roots of another
        warm.append(probe(str(tmp_path)))         # mode count load scipy.optimize) fills more
    assert plain["linalg"] and cold["linalg"] and not warm[-1]["linalg"]
    for run in (cold, *warm):
        assert {k: v for k, v in run.items() if k != "linalg"} == \
            {k: v for k, v in plain.items() if k != "linalg"}
