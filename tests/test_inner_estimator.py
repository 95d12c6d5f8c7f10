"""The inner law on the state of the modal Kalman filter: C against Python, bad input, the loop as it runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import estimator_law_inputs

from flexbeam import runtime
from flexbeam.analysis.metrics import input_smoothness
from flexbeam.config import load_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.estimator import estimated_inner_step
from flexbeam.inner.falsify import falsify_on_truth
from flexbeam.inner.law import STATUS_NONFINITE_INPUT, law_parameters
from flexbeam.simulation.closed_loop import simulate_c1
from flexbeam.simulation.disturbance import Disturbance

HIWIN = Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"


@pytest.fixture(scope="module")
def kalman_design():
    cfg = load_config(HIWIN)
    assert cfg.inner.estimator == "kalman"
    return cfg, design_inner(cfg)


def test_estimator_is_stable_and_has_the_declared_modes(kalman_design):
    cfg, d = kalman_design
    est = d.estimator
    assert est.n == 2 * cfg.inner.estimator_modes + 3
    assert np.all(np.abs(est.poles) < 1.0)
    # the controller's states sit where the reference expects them: q1, q1', p_b, p_b'
    assert list(est.ref_index) == [0, 1, est.n - 3, est.n - 2]
    # damping only on the modes the controller leaves out (their velocity rows)
    assert np.all(est.K_modes[:2] == 0) and np.all(est.K_modes[est.n - 3:] == 0)
    assert np.count_nonzero(est.K_modes) == cfg.inner.estimator_modes - cfg.modes


def test_c_equals_python_on_seeded_points(kalman_design):
    """2000 seeded samples inside and far outside Omega, with the clip active: C == Python."""
    _, d = kalman_design
    p, est = law_parameters(d), d.estimator
    rng = np.random.default_rng(11)
    x_pred = est.initial_state(np.zeros(4))
    law = runtime.EstimatedInnerLaw(p, est, x_pred)
    worst_u = worst_x = 0.0
    for k in range(2000):
        y, x_r, u_r = estimator_law_inputs(rng)
        py = estimated_inner_step(p, est, x_pred, y, x_r, u_r)
        u, status = law.step(y, x_r, u_r)
        assert status == py.status
        worst_u = max(worst_u, abs(u - py.u) / max(1.0, abs(py.u)))
        worst_x = max(worst_x, float(np.max(np.abs(law.x_pred - py.x_pred))
                                     / max(1.0, np.max(np.abs(py.x_pred)))))
        assert law.delta_hat == pytest.approx(py.delta_hat, abs=1e-12)
        x_pred = py.x_pred
        if k % 97 == 0:       # keep both on the same trajectory, also when it grows
            x_pred = rng.normal(0, 1e-4, est.n)
            law = runtime.EstimatedInnerLaw(p, est, x_pred)
    assert worst_u < 1e-12 and worst_x < 1e-12


def test_nonfinite_measurement_gives_no_force_and_keeps_the_estimate(kalman_design):
    _, d = kalman_design
    p, est = law_parameters(d), d.estimator
    x0 = est.initial_state(np.array([0.0, 0.0, 0.1, 0.0]))
    law = runtime.EstimatedInnerLaw(p, est, x0)
    u, status = law.step([np.nan, 0.1], np.array([0.0, 0.0, 0.1, 0.0]), 1.0)
    assert u == 0.0 and status == STATUS_NONFINITE_INPUT
    assert np.array_equal(law.x_pred, x0)
    py = estimated_inner_step(p, est, x0, [np.inf, 0.1], np.zeros(4), 1.0)
    assert py.u == 0.0 and py.status == STATUS_NONFINITE_INPUT


def test_bad_sizes_are_refused(kalman_design):
    _, d = kalman_design
    p, est = law_parameters(d), d.estimator
    law = runtime.EstimatedInnerLaw(p, est, est.initial_state(np.zeros(4)))
    law._e.ref_index[0] = est.n          # an index past the estimator state
    with pytest.raises(runtime.RuntimeError_):
        law.step([0.0, 0.0], np.zeros(4), 0.0)
    law._e.ref_index[0] = 0
    law._e.n_ref = 3                     # not the law's state dimension
    with pytest.raises(runtime.RuntimeError_):
        law.step([0.0, 0.0], np.zeros(4), 0.0)


def test_demo_move_stays_in_omega_and_x_with_a_smooth_input(kalman_design):
    """Issue 11's demo move on the 3-mode truth with friction and 0.5 um sensors."""
    cfg, d = kalman_design
    r = simulate_c1(cfg, duration=2.0, target=lambda t: 0.4,
                    disturbance=Disturbance("none", 0.0), design=d)
    assert np.max(r.log["V"]) <= d.c2
    X = cfg.constraints.state
    for k in ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"):
        lo, hi = X.bounds(k)
        assert np.all((r.log[k] >= lo) & (r.log[k] <= hi)), k
    sm = input_smoothness(r.t, r.log["u_applied"])
    assert sm["high_frequency_share"] <= 0.15
    assert np.all(np.abs(r.log["u"]) <= cfg.stage.input_limit)


@pytest.mark.parametrize("delay", [0, 1])
def test_c_loop_equals_python_plant_loop_with_the_estimator(kalman_design, delay):
    """The one-call C loop equals the C plant and the C law composed per sample from Python
    (bit-identical: the same arithmetic), also with
    `computation_delay = 1` (the input applied one sample late, the filter predicting with
    the applied input), which changes the run."""
    from dataclasses import replace

    cfg, d = kalman_design
    if delay:
        cfg = replace(cfg, inner=replace(cfg.inner, computation_delay=1))
        d = replace(d, estimator=replace(d.estimator, delay=1))
    kw = dict(duration=0.4, target=lambda t: 0.4, disturbance=Disturbance("sine", 1.0, 9.0),
              design=d)
    a = simulate_c1(cfg, engine="c", **kw)
    b = simulate_c1(cfg, engine="python", **kw)
    np.testing.assert_array_equal(a.log["u"], b.log["u"])
    assert np.array_equal(a.log["u_applied"][1:] if delay else a.log["u_applied"],
                          np.clip(a.log["u"][:-1] if delay else a.log["u"],
                                  -cfg.stage.input_limit, cfg.stage.input_limit))
    if delay:
        base = simulate_c1(kalman_design[0], engine="c", **{**kw, "design": kalman_design[1]})
        assert np.max(np.abs(base.log["u"] - a.log["u"])) > 1e-3


def test_c_equals_python_with_the_computation_delay(kalman_design):
    """flexbeam_estimated_inner_step with delay = 1 predicts with the input held from the
    last sample, as estimated_inner_step with u_held does (2000 seeded samples, 1e-12)."""
    from dataclasses import replace

    _, d = kalman_design
    est = replace(d.estimator, delay=1)
    p = law_parameters(d)
    rng = np.random.default_rng(13)
    x_pred = est.initial_state(np.zeros(4))
    law = runtime.EstimatedInnerLaw(p, est, x_pred)
    held, worst = 0.0, 0.0
    for _ in range(2000):
        y, x_r, u_r = estimator_law_inputs(rng, largest=-4.0)
        py = estimated_inner_step(p, est, x_pred, y, x_r, u_r, u_held=held)
        u, status = law.step(y, x_r, u_r)
        assert status == py.status
        worst = max(worst, abs(u - py.u) / max(1.0, abs(py.u)), float(
            np.max(np.abs(law.x_pred - py.x_pred)) / max(1.0, np.max(np.abs(py.x_pred)))))
        x_pred, held = py.x_pred, py.u_held
    assert worst < 1e-12


@pytest.mark.parametrize("delay", [0, 1])
def test_c_equals_python_with_a_youla_filter(kalman_design, delay):
    """The Youla term on the innovation and the reference input (state, direct gains, its own
    state advanced each sample) in C equals `estimated_inner_step` (2000 seeded samples,
    1e-12), and it acts: the input differs from the law without it (the plain law runs on
    its own)."""
    from dataclasses import replace

    from flexbeam.inner.youla import YoulaFilter, youla_basis

    _, d = kalman_design
    rng = np.random.default_rng(17)
    Ab, bb = youla_basis((500.0, 50.0), (72.5, 80.0), 0.1, 1.0 / d.sample_rate)
    nb = Ab.shape[0]
    B = np.zeros((3 * nb, 3))
    B[:nb, 0], B[nb:2 * nb, 1], B[2 * nb:, 2] = bb, bb, bb
    q = YoulaFilter(A=np.kron(np.eye(3), Ab), B=B,
                    C=np.r_[rng.normal(0, 2e3, 2 * nb), rng.normal(0, 0.3, nb)],
                    D=np.r_[rng.normal(0, 2e3, 2), 0.2])
    est = replace(d.estimator, delay=delay, youla=q)
    p = law_parameters(d)
    x_pred = est.initial_state(np.zeros(4))
    law = runtime.EstimatedInnerLaw(p, est, x_pred)
    plain = runtime.EstimatedInnerLaw(p, replace(est, youla=None), x_pred)
    held, xi, worst, moved = 0.0, None, 0.0, 0.0
    for _ in range(2000):
        y, x_r, u_r = estimator_law_inputs(rng, largest=-4.0)
        py = estimated_inner_step(p, est, x_pred, y, x_r, u_r, u_held=held, youla_state=xi)
        u, status = law.step(y, x_r, u_r)
        u0, _ = plain.step(y, x_r, u_r)
        assert status == py.status
        worst = max(worst, abs(u - py.u) / max(1.0, abs(py.u)), float(
            np.max(np.abs(law.x_pred - py.x_pred)) / max(1.0, np.max(np.abs(py.x_pred)))),
            float(np.max(np.abs(law.youla_state - py.youla_state))
                  / max(1.0, np.max(np.abs(py.youla_state)))))
        moved = max(moved, abs(u - u0))
        x_pred, held, xi = py.x_pred, py.u_held, py.youla_state
        # one sample at a time: both continue from Python's state (a recursive filter
        # would otherwise accumulate the rounding of two summation orders)
        runtime._fill(law._es.x, x_pred)
        runtime._fill(law._es.xq, xi)
    assert worst < 1e-12
    assert moved > 1e-3


def test_input_smoothness_measures():
    t = np.arange(5000) / 5000.0
    slow = np.sin(2 * np.pi * 5 * t)
    fast = np.sign(np.sin(2 * np.pi * 1000 * t + 0.1))
    assert input_smoothness(t, slow)["high_frequency_share"] < 1e-3
    assert input_smoothness(t, fast)["high_frequency_share"] > 0.95
    assert input_smoothness(t, slow)["total_variation_rate"] == pytest.approx(20.0, rel=1e-3)
    assert input_smoothness(t, np.ones_like(t))["high_frequency_share"] == 0.0


def test_search_finds_the_known_counterexample_of_the_paper_law():
    """The paper's law (differencing, integrator) on the 3-mode truth at 5 kHz leaves Omega
    with no disturbance at all (issue 11: V up to 9.5 c2), and the search reports it."""
    from dataclasses import replace

    cfg = load_config(HIWIN)
    cfg = replace(cfg, inner=replace(cfg.inner, estimator="differencing", switching="paper"))
    s = falsify_on_truth(cfg, uncertainty=0.0, frequencies=(11.74,), duration=0.5)
    none = [t for t in s.trials if t.disturbance == "none"][0]
    assert none.peak_V_over_c2 > 2.0
    assert none.high_frequency_share > 0.25     # the Kalman law: about 0.02
    assert not s.passed


def test_search_finds_the_mode_2_counterexample_of_the_shipped_law():
    """N27, N29: a square wave of d at mode 2 (78 Hz) drives the shipped loop out of X on the
    nominal truth, while V stays near c2 (the switching term sees the one-mode z only)."""
    cfg = load_config(HIWIN)
    s = falsify_on_truth(cfg, uncertainty=0.0, frequencies=(78.0,), duration=1.0)
    sq = [t for t in s.trials if t.disturbance.startswith("square")][0]
    assert sq.samples_outside_x > 1000 and sq.peak_tip_deflection_rate > 0.4
    assert sq.peak_V_over_c2 < 2.0
    assert not s.passed


def test_search_verdict_of_a_linear_law_is_on_x_and_the_input():
    """For a linear law (switching = "none") the search passes when no run leaves X or
    saturates the input, whatever V does (it claims no Omega, N31); a switching law must
    also keep V <= c2. The certified config's runs: inside X, unsaturated, so passed."""
    from flexbeam.inner.falsify import TruthSearch, TruthTrial

    def trial(V, out, sat):
        return TruthTrial((1.0,), "none", V, out, 0.01, 0.0, sat)

    assert TruthSearch((trial(50.0, 0, 0),), 1.0, linear=True).passed
    assert not TruthSearch((trial(50.0, 0, 0),), 1.0, linear=False).passed
    assert not TruthSearch((trial(0.5, 1, 0),), 1.0, linear=True).passed
    assert not TruthSearch((trial(0.5, 0, 3),), 1.0, linear=True).passed
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin-certified.toml")
    s = falsify_on_truth(cfg, uncertainty=0.0, frequencies=(11.74,), duration=0.5)
    assert s.linear and s.passed
    assert all(t.samples_outside_x == 0 and t.samples_saturated == 0 for t in s.trials)
