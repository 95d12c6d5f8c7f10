"""State space (8)-(10): entry-by-entry against (10), eigenvalues, outputs, ZOH, export."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexbeam.model import state_space
from flexbeam.model.beam import BeamModes
from flexbeam.model.plant import state_space_from_modes
from test_beam import _rig


def _paper_eq10(bm: BeamModes, k: float, b: float):
    """Transcription of (10), with the typo a_{2i,l+2} read as a_{2i,2l+2} (1-based indices)."""
    l = bm.count
    n = 2 * l + 2
    A = np.zeros((n + 1, n + 1))   # 1-based
    B = np.zeros(n + 1)
    Mq, w, xi = bm.Mq, bm.omega, bm.damping
    den = bm.Mb - np.sum(Mq**2)
    for i in range(1, l + 2):
        A[2 * i - 1, 2 * i] = 1.0
    for i in range(1, l + 1):
        A[2 * l + 2, 2 * i - 1] = Mq[i - 1] * w[i - 1] ** 2 / den
        A[2 * l + 2, 2 * i] = 2 * Mq[i - 1] * xi[i - 1] * w[i - 1] / den
    A[2 * l + 2, 2 * l + 2] = -b / den
    for i in range(1, l + 1):
        A[2 * i, 2 * i - 1] = -Mq[i - 1] * A[2 * l + 2, 2 * i - 1] - w[i - 1] ** 2
        A[2 * i, 2 * i] = -Mq[i - 1] * A[2 * l + 2, 2 * i] - 2 * xi[i - 1] * w[i - 1]
        for j in range(1, l + 1):
            if j != i:
                A[2 * i, 2 * j - 1] = -Mq[i - 1] * A[2 * l + 2, 2 * j - 1]
                A[2 * i, 2 * j] = -Mq[i - 1] * A[2 * l + 2, 2 * j]
        A[2 * i, 2 * l + 2] = -Mq[i - 1] * A[2 * l + 2, 2 * l + 2]
    B[2 * l + 2] = k / den
    for i in range(1, l + 1):
        B[2 * i] = -Mq[i - 1] * B[2 * l + 2]
    return A[1:, 1:], B[1:]


@pytest.mark.parametrize("modes", [1, 2, 3, 6])
@pytest.mark.parametrize("tip_mass", [0.0, 0.05])
def test_state_space_equals_paper_eq10_entry_by_entry(modes, tip_mass):
    cfg = _rig(tip_mass, damping=(0.01, 0.004))
    model = state_space(cfg, modes)
    A10, B10 = _paper_eq10(model.modes, cfg.stage.force_constant, cfg.stage.viscous_friction)
    scale = np.abs(A10).max()
    np.testing.assert_allclose(model.A, A10, rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(model.B[:, 0], B10, rtol=1e-12, atol=1e-15)


def test_literal_eq10_typo_would_be_wrong():
    """Reading a_{2i,l+2} literally puts the friction coupling in the wrong column for l >= 2."""
    cfg = _rig(0.0)
    model = state_space(cfg, 2)
    l = 2
    # column l+2 (1-based) = 4 is q2_dot; the friction coupling lives in column 2l+2 = 6
    assert model.A[1, l + 1] != pytest.approx(-model.modes.Mq[0] * model.A[2 * l + 1, 2 * l + 1])
    assert model.A[1, 2 * l + 1] == pytest.approx(-model.modes.Mq[0] * model.A[2 * l + 1, 2 * l + 1])


def test_open_loop_eigenvalues():
    # b = 0, xi = 0: a double zero (rigid body) and purely imaginary pairs
    cfg = _rig(0.0, damping=(0.0,))
    bm = state_space(cfg, 3).modes
    m0 = state_space_from_modes(bm, 45.0, 0.0)
    ev = np.linalg.eigvals(m0.A)
    assert np.sum(np.abs(ev) < 1e-6) == 2
    osc = ev[np.abs(ev) > 1e-6]
    assert len(osc) == 6 and np.all(np.abs(osc.real) < 1e-8 * np.abs(osc))
    # the coupled frequencies lie above the clamped ones (the base moves with the beam)
    f = np.sort(np.abs(osc.imag))[::2]
    assert np.all(f > bm.omega) and np.all(f < 1.1 * bm.omega)
    # b > 0 shifts one of the pair to about -b/M_b; damping makes the pairs decay
    cfg = _rig(0.0, damping=(0.01,))
    model = state_space(cfg, 3)
    ev = np.linalg.eigvals(model.A)
    real = np.sort(ev[np.abs(ev.imag) < 1e-9].real)
    assert len(real) == 2 and abs(real[1]) < 1e-12
    assert real[0] == pytest.approx(-32.0 / model.modes.Mb, rel=0.01)
    assert np.all(ev[np.abs(ev.imag) > 1e-9].real < 0)


def test_output_rows_and_input_in_volts(hiwin):
    model = state_space(hiwin, 2)
    bm = model.modes
    x = np.array([1e-4, 2e-3, -3e-5, 1e-3, 0.2, 0.5])
    w = bm.phi_tip @ x[[0, 2]]
    np.testing.assert_allclose(model.outputs @ x, [x[4] + w, w, bm.phi_tip @ x[[1, 3]], 0.2, 0.5])
    np.testing.assert_array_equal(model.C[0], model.outputs[0])
    # one volt = k newtons on the stage row of (6): M eta'' = f u
    acc = np.linalg.solve(model.mass, model.force)
    np.testing.assert_allclose(model.B[1::2, 0], acc)
    # the rigid-body response: steady velocity k u / b for a constant input
    ev_scale = hiwin.stage.force_constant / hiwin.stage.viscous_friction
    keep = [i for i in range(6) if i != 4]            # drop p_b: its column of A is zero
    v_ss = -np.linalg.solve(model.A[np.ix_(keep, keep)], model.B[keep, 0])[-1]
    assert v_ss == pytest.approx(ev_scale, rel=1e-9)


def test_zoh_matches_ode_integration(hiwin):
    model = state_space(hiwin, 3)
    dt = 2e-4
    Ad, Bd = model.discretize(dt)
    x0 = np.array([1e-4, -1e-3, 2e-5, 0.0, -1e-6, 1e-3, 0.1, 0.3])
    u = 3.7
    sol = solve_ivp(lambda t, x: model.A @ x + model.B[:, 0] * u, (0, dt), x0, method="DOP853",
                    rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Ad @ x0 + Bd[:, 0] * u, sol.y[:, -1], rtol=1e-9, atol=1e-13)


def test_export_to_python_control(hiwin):
    control = pytest.importorskip("control")
    model = state_space(hiwin, 2)
    sys = model.to_control()
    assert isinstance(sys, control.StateSpace)
    np.testing.assert_array_equal(sys.A, model.A)
    np.testing.assert_array_equal(sys.C, model.outputs)
    # DC gain from u to base velocity = k / b
    g = control.evalfr(sys[4, 0], 1e-9j)
    assert abs(g) == pytest.approx(45.0 / 32.0, rel=1e-6)


def test_c_propagate_matches_python(hiwin):
    from flexbeam import runtime

    model = state_space(hiwin, 3)
    Ad, Bd = model.discretize(2e-4)
    rng = np.random.default_rng(5)
    for _ in range(100):
        x = rng.normal(0, 1e-2, model.n_states)
        u = rng.uniform(-12, 12)
        np.testing.assert_allclose(runtime.propagate(Ad, Bd, u, x), Ad @ x + Bd[:, 0] * u,
                                   rtol=1e-13, atol=1e-18)
    with pytest.raises(runtime.RuntimeError_, match="state dimension"):
        runtime.propagate(np.eye(43), np.zeros(43), 0.0, np.zeros(43))


def test_c_saturation():
    from flexbeam import runtime

    assert runtime.saturate(3.0, 10.0) == 3.0
    assert runtime.saturate(12.0, 10.0) == 10.0
    assert runtime.saturate(-np.inf, 10.0) == -10.0
    assert runtime.saturate(np.nan, 10.0) == 0.0
