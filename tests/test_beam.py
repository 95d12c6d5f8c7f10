"""Beam modes (section II) against textbook roots, asymptotes, a finite-element beam, closed forms."""

import copy

import numpy as np
import pytest
from scipy.linalg import eigh

from flexbeam.config import parse_config
from flexbeam.model import beam_modes, frequency_function, frequency_roots
from flexbeam.model.beam import mode_shape_unscaled
from flexbeam.testvectors import REFERENCE_RIG

TEXTBOOK = [1.87510407, 4.69409113, 7.85475744, 10.99554073, 14.13716839]


def test_clamped_free_roots_match_textbook():
    beta = frequency_roots(0.0, 5)
    np.testing.assert_allclose(beta, TEXTBOOK, rtol=0, atol=6e-9)


def test_clamped_free_roots_match_asymptote():
    # cos(b) cosh(b) = -1  =>  b_i = b0 + 2 (-1)^(i+1) e^{-b0} + O(e^{-2 b0}), b0 = (2i-1) pi / 2
    beta = frequency_roots(0.0, 25)
    i = np.arange(1, 26)
    b0 = (2 * i - 1) * np.pi / 2
    corrected = b0 + 2.0 * (-1.0) ** (i + 1) * np.exp(-b0)
    assert np.all(np.abs(beta[5:] - corrected[5:]) < 1e-12 * beta[5:])
    assert np.all(np.abs(beta[1:] - b0[1:]) < 0.02)


@pytest.mark.parametrize("mu", [0.0, 0.05, 0.5, 1.0, 10.0, 1000.0])
def test_roots_bracketed_in_extended_precision(mu):
    """Each root is within 1e-10 relative: the scaled equation changes sign across
    [b (1 - 1e-10), b (1 + 1e-10)] when evaluated in long double."""
    beta = frequency_roots(mu, 20)
    assert np.all(np.isfinite(beta)) and np.all(np.diff(beta) > 1.0)
    ld = np.longdouble
    for b in beta:
        lo, hi = ld(b) * (1 - ld(1e-10)), ld(b) * (1 + ld(1e-10))
        f = [np.cosh(x) ** -1 + np.cos(x) + ld(mu) * x * (np.cos(x) * np.tanh(x) - np.sin(x))
             for x in (lo, hi)]
        assert f[0] * f[1] < 0, (mu, b)


def test_scaled_function_has_no_overflow():
    with np.errstate(over="raise", invalid="raise"):
        v = frequency_function(np.array([1e3, 1e5]), 3.0)
    assert np.all(np.isfinite(v))


def _fem_beta(mu, count, elements=40):
    """Hermite-cubic finite-element clamped beam (EI = rho = L = 1) with a tip point mass mu."""
    h = 1.0 / elements
    ke = np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                   [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]) / h**3
    me = h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                             [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    n = 2 * (elements + 1)
    K, M = np.zeros((n, n)), np.zeros((n, n))
    for e in range(elements):
        s = slice(2 * e, 2 * e + 4)
        K[s, s] += ke
        M[s, s] += me
    M[n - 2, n - 2] += mu
    K, M = K[2:, 2:], M[2:, 2:]
    w2 = eigh(K, M, eigvals_only=True, subset_by_index=[0, count - 1])
    return np.sqrt(np.sqrt(w2))


@pytest.mark.parametrize("mu", [0.0, 0.2, 1.0, 5.0])
def test_roots_with_tip_mass_match_finite_elements(mu):
    # h^4 discretisation error and the conditioning of K limit the FEM to about 1e-5
    np.testing.assert_allclose(frequency_roots(mu, 5), _fem_beta(mu, 5), rtol=1e-5)


def _rig(tip_mass=0.0, damping=(0.0,), measured=None):
    """The reference rig of the test vectors with a given tip mass, damping, measured omega."""
    d = copy.deepcopy(REFERENCE_RIG)
    d["beam"].update(tip_mass=tip_mass, damping_ratios=list(damping))
    d["beam"].pop("measured_frequencies", None)
    d.pop("inner", None)
    if measured:
        d["beam"]["measured_frequencies"] = list(measured)
    return parse_config(d)


@pytest.mark.parametrize("tip_mass", [0.0, 0.02, 0.3])
def test_modes_are_orthonormal_in_the_mass_inner_product(tip_mass):
    cfg = _rig(tip_mass)
    bm = beam_modes(cfg.beam, cfg.stage, 20)
    rho, L, m = cfg.beam.linear_density, cfg.beam.length, cfg.beam.tip_mass
    xg, wg = np.polynomial.legendre.leggauss(300)          # independent quadrature
    x = 0.5 * L * (xg + 1)
    w = 0.5 * L * wg
    Phi = np.array([bm.shape(i, x) for i in range(20)])
    G = rho * (Phi * w) @ Phi.T + m * np.outer(bm.phi_tip, bm.phi_tip)
    np.testing.assert_allclose(G, np.eye(20), atol=1e-9)


def test_stable_shapes_for_high_modes_against_naive_formula():
    for b in frequency_roots(0.0, 5):      # the naive form is still accurate to 1e-9 here
        s = np.linspace(0, 1, 50)
        xi = b * s
        sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
        naive = np.cosh(xi) - np.cos(xi) - sigma * (np.sinh(xi) - np.sin(xi))
        np.testing.assert_allclose(mode_shape_unscaled(b, s), naive, atol=1e-9)
    b40 = frequency_roots(0.0, 40)[-1]
    tip = mode_shape_unscaled(b40, 1.0)
    assert np.isfinite(tip) and abs(abs(tip) - 2.0) < 1e-9   # |psi_i(L)| = 2 for clamped-free


def test_clamped_free_closed_forms_for_tip_value_and_modal_mass():
    # normalised clamped-free modes: phi_i(L) = 2 (-1)^(i+1) / sqrt(rho L),
    # integral of psi_i over [0, L] = 2 sigma_i L / beta_i  =>  M_qi = 2 sigma_i sqrt(rho L) / beta_i
    cfg = _rig(0.0)
    bm = beam_modes(cfg.beam, cfg.stage, 10)
    rhoL = cfg.beam.linear_density * cfg.beam.length
    i = np.arange(1, 11)
    np.testing.assert_allclose(bm.phi_tip, 2 * (-1.0) ** (i + 1) / np.sqrt(rhoL), rtol=1e-12)
    b = bm.beta
    sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    np.testing.assert_allclose(bm.Mq, 2 * sigma * np.sqrt(rhoL) / b, rtol=1e-11)
    assert bm.Mb == pytest.approx(15.0 + rhoL)


def test_hiwin_numbers(hiwin):
    bm = beam_modes(hiwin.beam, hiwin.stage, 3)
    rho = 2.7e3 * 3.98e-2 * 2.4e-3
    assert hiwin.beam.linear_density == pytest.approx(rho)
    assert hiwin.beam.second_moment == pytest.approx(4.585e-11, rel=1e-3)   # paper: 4.585e-11
    assert bm.phi_tip[0] == pytest.approx(6.226887, rel=1e-6)
    assert bm.Mq[0] == pytest.approx(0.251487, rel=1e-5)
    assert bm.Mb == pytest.approx(15.1031616, rel=1e-9)
    # omega_i = beta_i^2 / L^2 sqrt(EI / rho)
    ei_rho = np.sqrt(71.7e9 * 4.585e-11 / rho)
    np.testing.assert_allclose(bm.omega_theory, bm.beta**2 / 0.16 * ei_rho, rtol=1e-3)
    np.testing.assert_allclose(bm.omega_theory, [78.4565, 491.679, 1376.71], rtol=1e-5)
    np.testing.assert_allclose(bm.omega, [72.5, 490.0, 1567.0])      # measured override
    # theory vs measured: mode 1 is 8 % stiff, mode 2 within 0.4 %, mode 3 12 % soft
    rel = bm.omega_theory / bm.omega - 1
    assert 0.07 < rel[0] < 0.09 and abs(rel[1]) < 0.005 and -0.13 < rel[2] < -0.11


def test_measured_frequencies_override_only_listed_modes():
    cfg = _rig(measured=[70.0])
    bm = beam_modes(cfg.beam, cfg.stage, 3)
    assert bm.omega[0] == 70.0
    np.testing.assert_array_equal(bm.omega[1:], bm.omega_theory[1:])


def test_damping_ratio_last_value_repeats():
    cfg = _rig(damping=(0.02, 0.01))
    bm = beam_modes(cfg.beam, cfg.stage, 4)
    np.testing.assert_array_equal(bm.damping, [0.02, 0.01, 0.01, 0.01])
