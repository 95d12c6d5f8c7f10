"""The performance limit: closed forms, the optimal law re-simulated, and the rig's law above it."""

from __future__ import annotations

import numpy as np
import pytest

from flexbeam.config import load_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.limits import peak_limit, performance_limit, performance_limit_text

from pathlib import Path

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
T = 1e-3


def test_an_integrator_is_dead_beat_and_no_law_does_better():
    """x+ = x + T(u + Delta), y = x: the first sample T d cannot be avoided, a dead-beat law
    cancels the rest, so the limit is T d for every horizon."""
    for H in (2, 5, 30):
        lim = peak_limit([[1.0]], [T], [[1.0]], [1.0], 2.0, [0.0], input_limit=100.0,
                         horizon=H)
        assert lim.value == pytest.approx(T * 2.0, rel=1e-6)
        assert lim.input_peak.sum() <= 100.0 * (1 + 1e-9)


def test_an_integrator_with_half_the_input_it_needs():
    """|u| l1 budget d/2: the best law spends it at once, x stays at T d / 2 afterwards, so the
    truncated peak is T d (1 + (H - 2) / 2)."""
    d, H = 2.0, 12
    lim = peak_limit([[1.0]], [T], [[1.0]], [1.0], d, [0.0], input_limit=d / 2, horizon=H)
    assert lim.value == pytest.approx(T * d * (1 + 0.5 * (H - 2)), rel=1e-6)
    assert lim.input_peak.sum() == pytest.approx(d / 2, rel=1e-6)


def test_the_computation_delay_costs_one_more_sample():
    """With u_k from y_{k-1} the dead-beat law acts one sample later: x_1 = x_2 = T d."""
    lim = peak_limit([[1.0]], [T], [[1.0]], [1.0], 2.0, [0.0], input_limit=100.0, horizon=10,
                     delay=1)
    assert lim.value == pytest.approx(2 * T * 2.0, rel=1e-6)


def _simulate(A, B, Cy, cz, lim, inputs, H):
    """The optimal law run sample by sample against each unit impulse: truncated l1 norms."""
    F, L, Q = lim.state_feedback, lim.observer_gain, lim.taps
    n, p = A.shape[0], Cy.shape[0]
    z1, u1 = np.zeros(p + 1), np.zeros(p + 1)
    for j in range(p + 1):
        x, xh, e_hist = np.zeros(n), np.zeros(n), np.zeros((p, H))
        for k in range(H):
            v = np.zeros(p)
            dist = 1.0 if (j == 0 and k == 0) else 0.0
            if j > 0 and k == 0:
                v[j - 1] = 1.0
            e = Cy @ x + v - Cy @ xh
            e_hist = np.roll(e_hist, 1, axis=1)
            e_hist[:, 0] = e
            u = -F @ xh + np.sum(Q * e_hist)
            z1[j] += abs(cz @ x)
            u1[j] += abs(u)
            x, xh = A @ x + B * (u + dist), A @ xh + B * u + L @ e
    return z1 * inputs, u1 * inputs


def test_the_optimal_law_resimulated_gives_the_programme_s_value():
    """A two-mass plant with noisy position sensors: the LP's Youla taps, run as a law in a
    plain loop, give the LP's per-input norms of z and u (two computations of the same
    numbers)."""
    from flexbeam.model.plant import zoh

    m1, m2, k, c = 1.0, 0.2, 400.0, 0.4
    Ac = np.array([[0, 1, 0, 0], [-k / m1, -c / m1, k / m1, c / m1], [0, 0, 0, 1],
                   [k / m2, c / m2, -k / m2, -c / m2]])
    Bc = np.array([[0.0], [1 / m1], [0.0], [0.0]])
    A, B = zoh(Ac, Bc, 2e-3)
    B = B[:, 0]
    Cy = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    cz = np.array([0, 0, 0, 1.0])
    d, nb, H = 1.0, np.array([1e-4, 2e-4]), 60
    lim = peak_limit(A, B, Cy, cz, d, nb, input_limit=5.0, horizon=H)
    zs, us = _simulate(A, B, Cy, cz, lim, np.r_[d, nb], H)
    assert zs == pytest.approx(lim.by_input, rel=1e-5, abs=1e-12)
    assert us == pytest.approx(lim.input_peak, rel=1e-5, abs=1e-12)
    assert lim.value == pytest.approx(zs.sum(), rel=1e-5)
    assert us.sum() <= 5.0 * (1 + 1e-6)
    # a longer horizon can only raise the bound
    assert peak_limit(A, B, Cy, cz, d, nb, input_limit=5.0, horizon=2 * H).value >= \
        lim.value * (1 - 1e-7)


def test_the_rig_s_linear_law_lies_above_the_limit():
    """hiwin-certified.toml: the limit over every LTI law (short horizon: a lower bound still)
    is below the shipped law's own l1 peak of w' from the same inputs."""
    cfg = load_config(CONFIGS / "hiwin-certified.toml")
    lim = performance_limit(cfg, design_inner(cfg), horizon=40)
    law = lim.law_peak["disturbance"] + lim.law_peak["quantisation"]
    assert 0 < lim.bound.value < law
    assert lim.bound.by_input[0] <= lim.law_peak["disturbance"]
    assert "no such law" in performance_limit_text(lim)


def test_a_plant_the_measurements_cannot_stabilise_is_refused():
    """A rigid body seen only through its velocity: its position is not detectable."""
    A = [[1.0, T], [0.0, 1.0]]
    with pytest.raises(ValueError, match="not detectable"):
        peak_limit(A, [0.0, T], [[0.0, 1.0]], [1.0, 0.0], 1.0, [1e-3], input_limit=10.0)


def test_a_plant_its_input_cannot_stabilise_is_refused():
    """Two integrators, the input driving only the second: the first is not stabilisable
    (the PBH test decides, not the Riccati solver's own failure)."""
    A = [[1.0, 0.0], [0.0, 1.0]]
    with pytest.raises(ValueError, match="not stabilisable"):
        peak_limit(A, [0.0, T], [[1.0, 0.0], [0.0, 1.0]], [1.0, 0.0], 1.0, [1e-3, 1e-3],
                   input_limit=10.0)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="horizon = 1"):
        peak_limit([[1.0]], [T], [[1.0]], [1.0], 1.0, [0.0], input_limit=1.0, horizon=1)
    with pytest.raises(ValueError, match="input_limit = 0"):
        peak_limit([[1.0]], [T], [[1.0]], [1.0], 1.0, [0.0], input_limit=0.0)
    with pytest.raises(ValueError, match="signal = 'speed'"):
        performance_limit(load_config(CONFIGS / "hiwin-certified.toml"), signal="speed")
