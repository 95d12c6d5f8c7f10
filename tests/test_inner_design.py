"""Inner-loop design: Lyapunov, Lemma 1 on the shell, saturation, Steps 1-3, paper numbers."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize

from flexbeam.inner.certificate import min_ratio_on_ellipsoid
from flexbeam.inner.design import DesignError, design_inner, proposal
from flexbeam.inner.law import law_parameters, sigma
from flexbeam.inner.spillover import spillover
from flexbeam.model import state_space

@pytest.fixture(scope="module")
def hiwin(hiwin):
    """These tests are of the paper's switching term sigma_1 of (18); configs/hiwin-switching.toml runs
    the one-step form (docs/paper-notes.md N27)."""
    from dataclasses import replace as _replace

    return _replace(hiwin, inner=_replace(hiwin.inner, switching="paper"))



def shell_points(design, level, count, seed):
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(design.P)
    y = rng.normal(size=(count, design.model.n_states))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    return np.sqrt(level) * np.linalg.solve(L.T, y.T).T


def worst_case_dV(design, z):
    """dV/dt on rows of z with everything against the design: |Delta'| = d and Delta_hat = dbar
    with the signs that push V up, |u_r| = budget with the sign that pushes |u| up.
    Returns (dV, |u|)."""
    p = law_parameters(design)
    A, B = design.model.A, design.model.B[:, 0]
    sig, V, zPB, Kz, _ = sigma(p, z)
    s = np.sign(zPB)
    delta = design.disturbance_bound * s
    dhat = -design.integrator_bound * s if design.integrator else 0.0 * s
    v = -sig - dhat
    u_r = design.reference_input_limit * np.where(v >= 0, 1.0, -1.0)
    u = u_r - sig - dhat
    u_applied = np.clip(u, -design.input_limit, design.input_limit)
    zdot = z @ A.T + np.outer(u_applied - u_r + delta, B)
    dV = 2 * np.einsum("ki,ij,kj->k", z, design.P, zdot)
    return dV, np.abs(u)


def test_lyapunov_residual_and_positive_definite(hiwin):
    d = design_inner(hiwin)
    A_cl = d.model.A - d.model.B @ d.K[None, :]
    res = A_cl.T @ d.P + d.P @ A_cl + d.Q
    assert np.linalg.norm(res) / np.linalg.norm(d.Q) < 1e-10
    assert np.all(np.linalg.eigvalsh(d.P) > 0) and np.allclose(d.P, d.P.T, rtol=0, atol=0)
    assert d.certificate.check("lyapunov_residual").ok


@pytest.mark.parametrize("integrator", [True, False])
def test_lemma1_dV_negative_on_the_shell_with_worst_disturbance(hiwin, integrator):
    cfg = replace(hiwin, inner=replace(hiwin.inner, integrator=integrator))
    d = design_inner(cfg)
    assert d.certified
    z = shell_points(d, d.c2, 10_000, seed=11 + integrator)
    dV, u = worst_case_dV(d, z)
    assert np.all(np.isfinite(dV))
    assert np.all(u <= d.input_limit), "the certified budget must rule out saturation"
    assert np.all(dV < 0), f"max dV/dt on the shell: {dV.max()}"
    # inside Omega V may grow (Lemma 2 claims a decrease only above c3, here c3 >> c2),
    # but the input still never saturates
    zi = shell_points(d, 1.0, 10_000, seed=5) * np.sqrt(
        np.random.default_rng(6).uniform(0, d.c2, 10_000))[:, None]
    assert np.all(worst_case_dV(d, zi)[1] <= d.input_limit)


def test_input_within_limit_everywhere_in_omega(hiwin):
    d = design_inner(hiwin)
    p = law_parameters(d)
    rng = np.random.default_rng(12)
    z = shell_points(d, 1.0, 20_000, 13) * np.sqrt(rng.uniform(0, d.c2, 20_000))[:, None]
    sig = sigma(p, z)[0]
    u_r = rng.uniform(-1, 1, 20_000) * d.reference_input_limit
    dh = rng.uniform(-1, 1, 20_000) * d.integrator_bound
    assert np.max(np.abs(u_r - sig - dh)) <= d.input_limit


def test_paper_literal_parameters_fail_with_a_real_witness(hiwin_paper):
    d = design_inner(hiwin_paper)
    assert not d.certified
    failed = {c.name for c in d.certificate.failed}
    assert "c2_input" in failed
    c = d.certificate.check("c2_input")
    assert c.value == 0.5 and c.limit == pytest.approx(0.35960, rel=1e-4)
    # the failure is real: on the shell V = c2 there is a point with dV/dt > 0 under an
    # admissible disturbance (|Kz| reaches sqrt(c2 kappa) = 1.949 > eps = 1.653)
    p = law_parameters(d)

    def worst(zflat):
        z = zflat[None, :]
        z = z * np.sqrt(d.c2 / (z @ d.P @ z.T).item())
        sig, V, zPB, Kz, _ = sigma(p, z)
        delta_tilde = d.sigma_disturbance * np.sign(zPB)     # Delta' - Delta_hat, worst case
        zdot = z @ d.model.A.T + np.outer(-sig + delta_tilde, d.model.B[:, 0])
        return -2.0 * (z @ d.P @ zdot.T).item()

    z0 = np.linalg.solve(d.P, d.K)
    best = min((minimize(worst, s * z0 + 1e-3 * np.random.default_rng(k).normal(size=4) * z0,
                         method="Nelder-Mead") for k, s in enumerate([1, -1, 1, -1])),
               key=lambda r: r.fun)
    assert -best.fun > 0, "expected a point of the shell where V increases"
    # and the paper's budget (27) allows saturation once Delta_hat is added
    assert d.certificate.notes and "6.12478" in d.certificate.notes[0]
    # the proposal with the same K, Q certifies the Lemma 1 conditions
    prop = proposal(hiwin_paper, d)
    assert prop.certified and prop.epsilon > 1.653


def test_steps_1_to_3_choose_passing_values(hiwin):
    cfg = replace(hiwin, inner=replace(hiwin.inner, epsilon=None, c1=None, c2=None))
    d = design_inner(cfg)
    assert d.certified
    assert d.epsilon == pytest.approx(np.sqrt(d.kappa * d.c2_limit_state))
    assert d.c2 == pytest.approx(0.95 * min(d.c2_limit_input, d.c2_limit_state))
    assert d.c1 == pytest.approx(0.8 * d.c2)


def test_binding_state_margin_with_the_paper_numbers_is_the_deflection_rate(hiwin_paper):
    d = design_inner(hiwin_paper)
    # the paper's Step 3 names only z_1 (the deflection); the binding output is its rate
    margins = {c.name: c.value / c.limit for c in d.certificate.checks if c.name.startswith("margin_")}
    assert max(margins, key=margins.get) == "margin_tip_deflection_rate"
    assert d.c2_limit_state == pytest.approx(0.5 * (0.03 / margins_extent(d, "tip_deflection_rate")) ** 2)


def margins_extent(d, name):
    return d.certificate.check(f"margin_{name}").value


def test_pole_placement_and_lqr(hiwin):
    poles = [-300.0, -120.0, complex(-5, 73), complex(-5, -73)]
    cfg = replace(hiwin, inner=replace(hiwin.inner, gains=None, poles=tuple(poles)))
    d = design_inner(cfg)
    np.testing.assert_allclose(np.sort_complex(d.closed_loop_poles), np.sort_complex(poles),
                               rtol=1e-8)
    cfg = replace(hiwin, inner=replace(hiwin.inner, gains=None, lqr_weights=(1.0, 1.0, 1e8, 1e3)))
    d = design_inner(cfg)
    assert np.all(d.closed_loop_poles.real < 0)
    cfg = replace(hiwin, inner=replace(hiwin.inner, gains=(-38.0, -38.0, -12000.0, -150.0)))
    with pytest.raises(DesignError, match="not Hurwitz"):
        design_inner(cfg)


def test_min_ratio_is_exact_against_sampling():
    rng = np.random.default_rng(0)
    for _ in range(5):
        n = 4
        M = rng.normal(size=(n, n))
        P = M @ M.T + n * np.eye(n)
        N = rng.normal(size=(n, n))
        Q = N @ N.T + 0.1 * np.eye(n)
        PB = rng.normal(size=n)
        mu = min_ratio_on_ellipsoid(P, Q, PB)
        L = np.linalg.cholesky(P)

        def ratio(y):
            y = y / np.linalg.norm(y)
            z = np.linalg.solve(L.T, y)
            return (z @ Q @ z) / (2 * abs(z @ PB))

        ys = rng.normal(size=(20_000, n))
        samples = np.array([ratio(y) for y in ys[:2000]])
        y0 = ys[np.argmin(samples)]
        for _ in range(4):
            r = minimize(ratio, y0, method="BFGS", options={"gtol": 1e-14})
            y0 = r.x
        best = r.fun
        assert mu <= best * (1 + 1e-9)
        assert mu >= best * (1 - 1e-8)


def test_sigma_is_continuous_across_c1_and_c2(hiwin):
    d = design_inner(replace(hiwin, inner=replace(hiwin.inner, relax_factor=4.0)))
    p = law_parameters(d)
    for level in (d.c1, d.c2, d.c_relax):
        z = shell_points(d, level, 2000, seed=3)
        for delta in (1e-6, 1e-9):
            lo = sigma(p, z * np.sqrt(1 - delta))[0]
            hi = sigma(p, z * np.sqrt(1 + delta))[0]
            assert np.max(np.abs(hi - lo)) < 1e3 * delta * (d.epsilon + d.sigma_disturbance)


def test_paper_numbers_reproduced_where_possible(hiwin_paper):
    d = design_inner(hiwin_paper)
    poles = d.closed_loop_poles
    pair = poles[np.abs(poles.imag) > 1][0]
    assert abs(pair.imag) == pytest.approx(73.79, rel=1e-3)       # paper: -1.2 +- 73.79i
    assert pair.real == pytest.approx(-1.2, abs=0.05)
    phi1 = d.model.modes.phi_tip[0]
    assert d.PB[2] == pytest.approx(4.1667e6, rel=1e-4)              # = Q_33 / (2 K_3)
    assert d.PB[1] == pytest.approx(0.00001e6, abs=0.000005e6)
    # with M = 15 kg the real poles are -306.9, -113.0 (paper: -219.87, -133.13); an effective
    # moving mass of 17.9 kg reproduces all the paper's numbers (docs/paper-notes.md, N11)
    real = np.sort(poles[np.abs(poles.imag) < 1].real)
    np.testing.assert_allclose(real, [-306.87, -113.01], rtol=1e-3)
    heavy = design_inner(replace(hiwin_paper, stage=replace(hiwin_paper.stage, mass=17.9)))
    hp = heavy.closed_loop_poles
    np.testing.assert_allclose(np.sort(hp[np.abs(hp.imag) < 1].real), [-219.87, -133.13],
                               rtol=5e-3)
    assert heavy.PB[3] == pytest.approx(0.0155e6, rel=5e-3)
    assert heavy.PB[0] / phi1 == pytest.approx(-0.0526e6, rel=0.05)
    assert np.sqrt(0.5 * heavy.kappa) == pytest.approx(1.653, rel=0.01)   # eps on the (19) bound


def test_spillover_mode3_unstable_without_damping(hiwin_paper, hiwin):
    d = design_inner(hiwin_paper)
    r = spillover(d, state_space(hiwin_paper, 3))
    assert not r.stable
    assert abs(r.least_stable_continuous.imag) == pytest.approx(1568, rel=0.01)   # mode 3
    assert r.least_stable_continuous.real > 0 and abs(r.least_stable_discrete) > 1
    d = design_inner(hiwin)
    r = spillover(d, state_space(hiwin, 3))
    assert r.stable and r.least_stable_continuous.real < -1
    # the discretised loop agrees with the continuous one for the slow modes
    slow = r.discrete_as_continuous[np.abs(r.discrete_as_continuous) < 200]
    for e in slow:
        assert np.min(np.abs(r.continuous - e)) < 0.02 * abs(e) + 0.05
