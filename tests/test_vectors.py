"""The committed C reference vectors hold what the Python reference computes from their inputs."""

from pathlib import Path

import numpy as np

from flexbeam import testvectors
from flexbeam.inner.law import InnerLawParameters, inner_step

VECTORS = Path(__file__).resolve().parents[1] / "runtime" / "tests" / "vectors"


def _load(name):
    return np.fromfile(VECTORS / name, dtype="<f8")


def test_saturate_vectors():
    v = _load("saturate.bin")
    rows = v[1:].reshape(int(v[0]), 3)
    expect = [np.nan_to_num(np.clip(u, -m, m), nan=0.0) for u, m, _ in rows]
    np.testing.assert_array_equal(rows[:, 2], expect)
    assert v.tobytes() == np.asarray(testvectors.saturate_vectors(), "<f8").tobytes()


def test_propagate_vectors():
    v = _load("propagate.bin")
    n, cases = int(v[0]), int(v[1])
    rows = v[2:].reshape(cases, n * n + n + 1 + 2 * n)
    for r in rows:
        Ad, Bd, u = r[:n * n].reshape(n, n), r[n * n:n * n + n], r[n * n + n]
        x0, x1 = r[n * n + n + 1:n * n + 2 * n + 1], r[n * n + 2 * n + 1:]
        np.testing.assert_allclose(Ad @ x0 + Bd * u, x1, rtol=1e-13, atol=1e-300)


def parse_inner(v):
    n, cases, integ = int(v[0]), int(v[1]), bool(v[2])
    k = 3
    K = v[k:k + n]; k += n
    P = v[k:k + n * n].reshape(n, n); k += n * n
    Q = v[k:k + n * n].reshape(n, n); k += n * n
    PB = v[k:k + n]; k += n
    c1, c2, c_relax, eps, D, dbar, gamma, dt, umax = v[k:k + 9]; k += 9
    p = InnerLawParameters(K=K, P=P, Q=Q, PB=PB, c1=c1, c2=c2, c_relax=c_relax, epsilon=eps,
                           sigma_disturbance=D,
                           integrator=integ, integrator_bound=dbar, integrator_gain=gamma, dt=dt,
                           input_limit=umax)
    rows = v[k:].reshape(cases, 2 * n + 7)
    return p, rows


def test_inner_vectors_match_python_law():
    p, rows = parse_inner(_load("inner.bin"))
    n = p.n
    x, x_r, u_r, dh = rows[:, :n], rows[:, n:2 * n], rows[:, 2 * n], rows[:, 2 * n + 1]
    r = inner_step(p, dh, x, x_r, u_r)
    np.testing.assert_allclose(r.u, rows[:, 2 * n + 2], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r.delta_hat, rows[:, 2 * n + 3], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(r.status, rows[:, 2 * n + 4])
    # the cases cover every branch: linear, blend, outside Omega, sigma_1 active and inactive
    V = rows[:, 2 * n + 5]
    assert (V <= p.c1).sum() > 100 and ((V > p.c1) & (V <= p.c2)).sum() > 100
    assert (V > p.c2).sum() > 50 and (rows[:, 2 * n + 4] == 4).sum() > 50


def test_pwa_vectors_match_python_locator():
    from flexbeam.outer.explicit import ExplicitLaw, Region
    from flexbeam.testvectors import PWA_DBL_KEYS, PWA_INT_KEYS

    v = _load("pwa.bin")
    p, _tol, nq = int(v[0]), v[1], int(v[2])
    pos, arrays = 3, {}
    for k in PWA_INT_KEYS + PWA_DBL_KEYS:
        n = int(v[pos])
        arrays[k] = v[pos + 1:pos + 1 + n]
        pos += 1 + n
    rs = arrays["row_start"].astype(int)
    A = arrays["A_rows"].reshape(-1, p)
    regions = [Region(A=A[rs[i]:rs[i + 1]], b=arrays["b"][rs[i]:rs[i + 1]],
                      f=arrays["gain"].reshape(-1, p)[i], g=arrays["offset"][i],
                      horizon=int(arrays["horizon"][i]), active=()) for i in range(len(rs) - 1)]
    tree = {k: arrays[k].astype(int) for k in ("node_dim", "node_left", "node_right", "leaf_items")}
    tree["node_split"] = arrays["node_split"]
    tree["node_normal"] = arrays["node_normal"].reshape(-1, p)
    regions = [Region(A=r.A, b=r.b, f=r.f, g=r.g, horizon=r.horizon, active=(),
                      base_lo=float(arrays["base_lo"][i]), base_hi=float(arrays["base_hi"][i]),
                      travel_lo=float(arrays["travel_lo"][i]), travel_hi=float(arrays["travel_hi"][i]))
               for i, r in enumerate(regions)]
    law = ExplicitLaw(regions=regions, lower=arrays["lower"], upper=arrays["upper"],
                      sample_period=0.02, budget=0.0, base_lower=arrays["base_limits"][0],
                      base_upper=arrays["base_limits"][1], tree=tree)
    rows = v[pos:].reshape(nq, p + 4)
    inside = 0
    for row in rows:
        u, region = law.evaluate(row[:p], row[p])
        assert region == int(row[p + 2]) and abs(u - row[p + 1]) <= 1e-12 * (1 + abs(u))
        inside += region >= 0
    assert inside > 10 and (rows[:, p + 2] < 0).sum() > 10


def test_sim_vectors_are_fresh():
    """sim.bin holds what the Python step loop computes now (regenerate: make vectors)."""
    committed = _load("sim.bin")
    fresh = np.asarray(testvectors.sim_vectors(), dtype="<f8")
    assert committed.shape == fresh.shape
    np.testing.assert_allclose(committed, fresh, rtol=1e-6, atol=1e-12)
