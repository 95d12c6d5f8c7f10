"""The inner-loop law: C runtime vs Python reference, special cases, the discrete projection."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from flexbeam import runtime
from flexbeam.inner.design import design_inner
from flexbeam.inner.law import (STATUS_NONFINITE_INPUT, STATUS_OK, STATUS_OUTSIDE_OMEGA,
                                STATUS_SATURATED, inner_step, law_parameters, sigma)
from flexbeam.testvectors import inner_cases


@pytest.fixture(scope="module")
def params(hiwin):
    """The paper's switching term sigma_1 of (18) (configs/hiwin-switching.toml runs one_step, N27)."""
    from dataclasses import replace

    return replace(law_parameters(design_inner(hiwin)), switching="paper")


@pytest.fixture(scope="module")
def params_one_step(hiwin):
    p = law_parameters(design_inner(hiwin))
    assert p.switching == "one_step"
    return p


def test_one_step_switching_c_equals_python_on_1e5_states(params_one_step):
    p = params_one_step
    x, x_r, u_r, dh = inner_cases(p, 100_000, seed=7)
    ref = inner_step(p, dh, x, x_r, u_r)
    law = runtime.InnerLaw(p)
    u_c = np.empty(len(x))
    for k in range(len(x)):
        law.delta_hat = dh[k]
        u_c[k], _ = law.step(x[k], x_r[k], u_r[k])
    np.testing.assert_allclose(u_c, ref.u, rtol=1e-12,
                               atol=1e-12 * (p.epsilon + p.sigma_disturbance + 10))


def test_one_step_switching_is_clipped_and_continuous_at_c1(params_one_step):
    """Beyond c1 the term is clip(r z, +-D'); at V = c1 sigma = Kz (continuous); r z is
    nearly proportional to z'PB (a relay with a linear band, of the sign of sigma_1), and
    unclipped it minimises V one step ahead."""
    from flexbeam.model.plant import zoh

    p = params_one_step
    Dp = p.sigma_disturbance + p.epsilon
    rng = np.random.default_rng(5)
    z = rng.normal(size=(2000, p.n)) * np.array([1e-4, 1e-2, 1e-5, 1e-3])
    V = np.einsum("ki,ij,kj->k", z, p.P, z)
    z_c1 = z * np.sqrt(p.c1 / V)[:, None]
    sig, V1, _, Kz, _ = sigma(p, z_c1)
    np.testing.assert_allclose(sig, Kz, rtol=1e-9, atol=1e-12)
    z_out = z * np.sqrt(3.0 * p.c2 / V)[:, None]
    sig, _, zPB, _, _ = sigma(p, z_out)
    rz = z_out @ p.step_row
    assert np.all(np.abs(sig) <= Dp * (1 + 1e-12))
    np.testing.assert_allclose(sig, np.clip(rz, -Dp, Dp), rtol=1e-12)
    clipped = np.abs(sig) == Dp
    assert 0 < clipped.sum() < len(sig)
    assert np.all(np.sign(sig[clipped]) == np.sign(zPB[clipped]))
    assert np.corrcoef(rz, zPB)[0, 1] > 0.999
    # unclipped, r z minimises V(A_d z - B_d sigma) over sigma
    k = np.flatnonzero(np.abs(rz) < Dp)[0]
    model_A, model_B = _model(p)
    Ad, Bd = zoh(model_A, model_B, p.dt)
    zk = z_out[k]
    Vn = lambda s: (Ad @ zk - Bd[:, 0] * s) @ p.P @ (Ad @ zk - Bd[:, 0] * s)
    assert Vn(rz[k]) <= min(Vn(rz[k] + 1e-3), Vn(rz[k] - 1e-3))


def test_c_agrees_with_python_on_1e5_states(params):
    x, x_r, u_r, dh = inner_cases(params, 100_000, seed=2024)
    ref = inner_step(params, dh, x, x_r, u_r)
    law = runtime.InnerLaw(params)
    u_c = np.empty(len(x))
    dh_c = np.empty(len(x))
    st_c = np.empty(len(x), dtype=int)
    for k in range(len(x)):
        law.delta_hat = dh[k]
        u_c[k], st_c[k] = law.step(x[k], x_r[k], u_r[k])
        dh_c[k] = law.delta_hat
    scale = abs(params.epsilon) + params.sigma_disturbance + 10
    assert np.all(np.isfinite(u_c))
    np.testing.assert_allclose(u_c, ref.u, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(dh_c, ref.delta_hat, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(st_c, ref.status)
    # the seeded cases do hit the shells and the zero crossings of z^T P B
    V = ref.V
    assert np.sum(np.abs(V / params.c1 - 1) < 1e-5) > 10_000
    assert np.sum(np.abs(V / params.c2 - 1) < 1e-3) > 10_000
    zPB = ref.zPB
    assert np.sum(np.abs(zPB) < 1e-3 * np.abs(x - x_r) @ np.abs(params.PB)) > 10_000


def test_zero_zPB_and_origin(params):
    n = params.n
    pb = params.PB
    z = np.zeros(n)
    z[1] = 1.0
    z -= (z @ pb) / (pb @ pb) * pb          # z^T P B = 0 (up to rounding)
    z *= np.sqrt(1.2 * params.c2 / (z @ params.P @ z))
    sig, V, zPB, Kz, _ = sigma(params, z[None, :])
    assert abs(zPB[0]) < 1e-9 * np.abs(z) @ np.abs(pb)
    # outside Omega with z^T P B ~ 0: sigma_1 = 0 (zQz >> 2|zPB| D'), and sigma is on its
    # way back to Kz (c2 < V < c_relax) when the law relaxes outside Omega
    from dataclasses import replace
    paper, params = params, replace(params, c_relax=4.0 * params.c2)
    sig, V, zPB, Kz, _ = sigma(params, z[None, :])
    assert V[0] > params.c2 and V[0] < params.c_relax
    expect = (V[0] - params.c2) * Kz[0] / (params.c_relax - params.c2)
    assert sig[0] == pytest.approx(expect, rel=1e-12)
    assert paper.c_relax == 0.0                    # the paper: sigma_1 everywhere outside
    assert sigma(paper, z[None, :])[0][0] == 0.0
    far = z * np.sqrt(2 * params.c_relax / V[0])
    assert sigma(params, far[None, :])[0][0] == pytest.approx(params.K @ far, rel=1e-12)
    r = inner_step(params, 0.0, np.zeros(n), np.zeros(n), 0.7)
    assert r.u[0] == 0.7 and r.status[0] == STATUS_OK


def test_nonfinite_inputs_give_safe_output(params):
    n = params.n
    law = runtime.InnerLaw(params, delta_hat=0.3)
    for x, xr, ur in [(np.full(n, np.nan), np.zeros(n), 0.0), (np.zeros(n), np.zeros(n), np.inf),
                      (np.zeros(n), np.r_[np.zeros(n - 1), -np.inf], 1.0)]:
        u, status = law.step(x, xr, ur)
        assert u == 0.0 and status == STATUS_NONFINITE_INPUT and law.delta_hat == 0.3
        r = inner_step(params, 0.3, x, xr, ur)
        assert r.u[0] == 0.0 and r.status[0] == STATUS_NONFINITE_INPUT and r.delta_hat[0] == 0.3


def test_discrete_projection_keeps_the_estimate_in_bounds(params):
    rng = np.random.default_rng(9)
    n = params.n
    law = runtime.InnerLaw(params)
    dbar = params.integrator_bound
    seen_upper = seen_lower = False
    zdir = params.PB / np.linalg.norm(params.PB)
    for k in range(20_000):
        sign = 1.0 if (k // 5000) % 2 == 0 else -1.0
        z = sign * 1e-4 * zdir + rng.normal(0, 1e-9, n)
        law.step(z, np.zeros(n), 0.0)
        assert -dbar <= law.delta_hat <= dbar
        seen_upper |= law.delta_hat == dbar
        seen_lower |= law.delta_hat == -dbar
    assert seen_upper and seen_lower
    # at the bound and pushed outward it stays there exactly (26)
    law.delta_hat = dbar
    law.step(1e-3 * zdir, np.zeros(n), 0.0)
    assert law.delta_hat == dbar


def test_status_flags(params):
    n = params.n
    z = np.linalg.solve(params.P, params.K)
    z *= np.sqrt(2.0 * params.c2 / (z @ params.P @ z))
    r = inner_step(params, 0.0, z, np.zeros(n), 0.0)
    assert r.status[0] & STATUS_OUTSIDE_OMEGA
    r = inner_step(params, 0.0, np.zeros(n), np.zeros(n), 12.0)
    assert r.status[0] == STATUS_SATURATED and r.u[0] == 12.0   # flagged, not clipped
    law = runtime.InnerLaw(params)
    u, status = law.step(np.zeros(n), np.zeros(n), 12.0)
    assert status == STATUS_SATURATED and u == 12.0


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=4, max_size=4),
       st.floats(-20, 20), st.floats(-1, 1))
def test_property_c_equals_python_and_bounded(params, zlist, ur, frac):
    z = np.array(zlist) * np.r_[1e-4, 1e-3, 1e-5, 1e-3] * 1e-3
    dh = frac * params.integrator_bound
    ref = inner_step(params, dh, z, np.zeros(4), ur)
    law = runtime.InnerLaw(params, delta_hat=dh)
    u, status = law.step(z, np.zeros(4), ur)
    assert np.isfinite(u) and status == ref.status[0]
    assert u == pytest.approx(ref.u[0], rel=1e-12, abs=1e-12)
    # |sigma| never exceeds max(|Kz|, D + eps), whatever the state
    assert abs(ref.sigma[0]) <= max(abs(ref.Kz[0]), params.sigma_disturbance + params.epsilon) + 1e-12


def _model(p):
    from pathlib import Path

    from flexbeam import load_config
    from flexbeam.model.plant import state_space

    m = state_space(load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"))
    return m.A, m.B
