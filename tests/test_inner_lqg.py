"""The linear LQG inner law (switching = "none", lqg_output_weights): its gains against python-control, C against Python, config errors, the loop as it runs."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import estimator_law_inputs

from flexbeam import runtime
from flexbeam.analysis.metrics import input_smoothness
from flexbeam.config import ConfigError, load_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.estimator import estimated_inner_step
from flexbeam.inner.law import law_parameters, sigma
from flexbeam.simulation.closed_loop import simulate_c1
from flexbeam.simulation.disturbance import parse_disturbance
from flexbeam.simulation.targets import parse_target

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
LQG = CONFIGS / "hiwin-lqg.toml"


@pytest.fixture(scope="module")
def lqg():
    cfg = load_config(LQG)
    return cfg, design_inner(cfg)


def test_the_gains_are_python_controls_dlqr(lqg):
    """K and K_modes are one discrete LQR on the filter's model: python-control's dlqr on the
    same (A, B, Q, R), built here from the config's weights, gives the same gain."""
    control = pytest.importorskip("control")
    cfg, d = lqg
    est = d.estimator
    m = est.model
    n = m.n_states
    s = cfg.inner
    C = np.array([m.output(k) * q for k, q in zip(
        ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"),
        s.lqg_output_weights)])
    Q = C.T @ C + 1e-9 * np.eye(n)
    Q[3, 3] += s.lqg_mode_weights[0] ** 2
    Q[5, 5] += s.lqg_mode_weights[1] ** 2
    G, _, _ = control.dlqr(est.A[:n, :n], est.B[:n, None], Q, s.lqr_input_weight)
    G = np.asarray(G)[0]
    assert np.allclose(d.K, G[est.ref_index], rtol=1e-7)
    others = [i for i in range(n) if i not in set(est.ref_index)]
    assert np.allclose(est.K_modes[others], G[others], rtol=1e-7)
    assert np.all(est.K_modes[est.ref_index] == 0) and est.K_modes[est.disturbance_index] == 0
    assert est.modes_limit == s.estimator_mode_damping_limit
    # the budget reserves the clip of that feedback and dbar, and |Kz| <= eps in Omega
    assert d.reference_input_limit == pytest.approx(
        d.input_limit - d.integrator_bound - d.epsilon - est.modes_limit)


def test_a_linear_law_is_not_certified_by_lemma_1(lqg):
    _, d = lqg
    assert not d.certified
    assert [c.name for c in d.certificate.failed] == ["lemma_1_covers_the_law"]
    assert any("switching = none" in n for n in d.certificate.notes)


def test_no_switching_is_kz_everywhere_and_c_equals_python(lqg):
    """sigma = Kz at every V, far beyond c2 too; the C law (run through law_parameters) equals
    the Python law on 2000 seeded samples."""
    _, d = lqg
    p = law_parameters(d)
    p_py = replace(p, switching="none", c1=d.c1, c2=d.c2)
    rng = np.random.default_rng(5)
    z = rng.normal(0, 1, (500, 4)) * np.array([1e-2, 1.0, 1e-2, 1.0])
    for params in (p, p_py):
        sig, V, _, Kz, _ = sigma(params, z)
        assert np.array_equal(sig, Kz)
    assert np.max(V) > 1e3 * d.c2
    est = d.estimator
    x_pred = est.initial_state(np.zeros(4))
    law = runtime.EstimatedInnerLaw(p, est, x_pred)
    worst = 0.0
    for k in range(2000):
        y, x_r, u_r = estimator_law_inputs(rng)
        py = estimated_inner_step(p, est, x_pred, y, x_r, u_r)
        py_none = estimated_inner_step(p_py, est, x_pred, y, x_r, u_r)
        u, status = law.step(y, x_r, u_r)
        assert status == py.status
        worst = max(worst, abs(u - py.u) / max(1.0, abs(py.u)),
                    abs(u - py_none.u) / max(1.0, abs(py.u)))
        x_pred = py.x_pred
    assert worst < 1e-12


def test_lqg_config_errors(tmp_path):
    base = LQG.read_text()
    cases = {
        'estimator = "kalman"': ('estimator = "differencing"', "inner.lqg_output_weights"),
        "estimator_mode_damping = 0.0 ": ("estimator_mode_damping = 0.02 ",
                                          "inner.estimator_mode_damping"),
        "lqg_mode_weights = [176.0, 664.0]": ("lqg_mode_weights = [176.0]",
                                              "inner.lqg_mode_weights"),
        "lqg_output_weights = [452.0, 27.7, 5272.0, 24.8]":
            ("lqg_output_weights = [452.0, 27.7, 5272.0, 24.8]\ngains = [1.0, 1.0, 1.0, 1.0]",
             "inner.gains"),
        'switching = "none"': ('switching = "linear"', "inner.switching"),
    }
    for old, (new, key) in cases.items():
        assert old in base, old
        p = tmp_path / "c.toml"
        p.write_text(base.replace(old, new))
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            load_config(p)


@pytest.mark.parametrize("spec", ["none", "adversarial", "square:2.2222222222222223@78",
                                  "square:2.2222222222222223@11.74"])
def test_the_demo_move_on_the_3_mode_truth_stays_in_x_with_a_smooth_input(lqg, spec):
    """N31: the issue's runs (1 s of the demo move, 3-mode truth, friction, sensors) with the
    linear LQG law: nothing outside X, no saturation, at most 15 % of the input's energy above
    150 Hz, also under the 78 Hz square wave that breaks the switching law (N27)."""
    cfg, d = lqg
    r = simulate_c1(cfg, duration=1.0, target=parse_target("0.4"),
                    disturbance=parse_disturbance(spec, cfg.disturbance_bound), design=d)
    L = r.log
    X = cfg.constraints.state
    for k in ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"):
        lo, hi = X.bounds(k)
        assert np.all((L[k] >= lo) & (L[k] <= hi)), k
    assert np.max(np.abs(L["u"])) < cfg.stage.input_limit
    assert input_smoothness(r.t, L["u"])["high_frequency_share"] <= 0.15
