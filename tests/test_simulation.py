"""Simulator core: the one C plant against solve_ivp and the energy balance, its friction bound, the C loops against their pieces composed from Python, Lemma 1 in closed loop."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexbeam.model import state_space
from flexbeam.model.plant import state_space_from_modes, zoh
from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1


def _exact(cfg, modes=1, fs=None, quantum=0.0):
    sim = replace(cfg.simulation, sensor_resolution=quantum, coulomb_friction=0.0,
                  truth_modes=modes)
    inner = cfg.inner if fs is None else replace(cfg.inner, sample_rate=fs)
    return replace(cfg, simulation=sim, inner=inner)


@pytest.mark.parametrize("spec,modes", [("none", 1), ("sine:1.5@3", 1), ("square:2.0@7", 3)])
def test_one_c_call_equals_the_c_pieces_composed_per_sample(hiwin, spec, modes):
    """The whole run in one C call (flexbeam_sim_run_periods, the reference computed first)
    and the same C plant, sensors, law and reference step called one sample at a time from
    Python: the same arithmetic in the same order, so the runs are bit-identical (this pins
    the loop's wiring, not the physics: that is the solve_ivp and energy tests below)."""
    cfg = _exact(hiwin, modes=modes, quantum=0.5e-6)
    kw = dict(duration=0.3, target=parse_target("square:0,0.4@0.15"),
              disturbance=parse_disturbance(spec, hiwin.disturbance_bound))
    c = simulate_c1(cfg, engine="c", **kw)
    py = simulate_c1(cfg, engine="python", **kw)
    assert np.all(np.isfinite(c.log["u"]))
    for key in c.log:
        np.testing.assert_array_equal(c.log[key], py.log[key], err_msg=key)


def _c_plant(Ad, Bd, tip_row, x0, **kw):
    from flexbeam import runtime

    args = dict(quantum=0.0, coulomb=0.0, stick_velocity=1e-4, input_limit=10.0, dt=2e-4)
    args.update(kw)
    return runtime.Plant(Ad=Ad, Bd=Bd, tip_row=tip_row, x0=x0, **args)


def test_c_truth_plant_matches_solve_ivp(hiwin):
    """The C plant's exact ZOH step (flexbeam_plant_advance, no friction) against an
    independent integration of x' = Ax + Bu with the input held (DOP853, rtol 1e-11)."""
    truth = state_space(hiwin, 3)
    dt = 2e-4
    Ad, Bd = zoh(truth.A, truth.B, dt)
    rng = np.random.default_rng(4)
    u = rng.uniform(-10, 10, 200)
    plant = _c_plant(Ad, Bd[:, 0], truth.output("tip_position"), np.zeros(truth.n_states), dt=dt)
    xs = [plant.x]
    for uk in u:
        plant.advance(uk)
        xs.append(plant.x)

    def f(t, y):
        k = min(int(t / dt), len(u) - 1)
        return truth.A @ y + truth.B[:, 0] * u[k]

    sol = solve_ivp(f, (0, dt * len(u)), np.zeros(truth.n_states), method="DOP853",
                    t_eval=dt * np.arange(len(u) + 1), rtol=1e-11, atol=1e-14,
                    max_step=dt / 4)
    scale = np.abs(sol.y).max(axis=1) + 1e-12
    assert np.max(np.abs(np.array(xs).T - sol.y) / scale[:, None]) < 1e-6
    # and the C plant's outputs are the model's output rows of its state
    pe, w, _, pb, vb = plant.true_outputs()
    x = plant.x
    assert pe == pytest.approx(truth.output("tip_position") @ x, rel=1e-12)
    assert (pb, vb) == (x[-2], x[-1]) and w == pytest.approx(pe - pb, rel=1e-12)


def test_energy_balance_of_the_undamped_beam_on_the_c_plant(hiwin):
    """xi = 0, b = 0: E = 1/2 eta'^T M eta' + 1/2 eta^T K eta changes by the work k u dp_b
    (a closed form), stepping the C plant."""
    bm = replace(state_space(hiwin, 3).modes, damping=np.zeros(3))
    m = state_space_from_modes(bm, hiwin.stage.force_constant, 0.0)
    Ad, Bd = zoh(m.A, m.B, 2e-4)

    def energy(x):
        eta, deta = x[0::2], x[1::2]
        return 0.5 * deta @ m.mass @ deta + 0.5 * eta @ m.stiffness @ eta

    x = np.zeros(m.n_states)
    x[0], x[2] = 1e-3, -2e-4                     # initial modal deflection
    plant = _c_plant(Ad, Bd[:, 0], m.output("tip_position"), x)
    e0, p0 = energy(x), x[-2]
    u = 0.7
    for _ in range(10_000):
        plant.advance(u)
    x = plant.x
    work = hiwin.stage.force_constant * u * (x[-2] - p0)
    assert energy(x) - e0 == pytest.approx(work, rel=1e-8)


def test_c_sensors_quantise_and_difference(hiwin):
    """The C sensors against their definition: positions rounded to the quantum (noise added
    first), velocities by backward differences, 0 at the first sample; the strain row."""
    truth = state_space(hiwin, 1)
    Ad, Bd = zoh(truth.A, truth.B, 2e-4)
    q, dt = 1e-6, 2e-4
    x0 = np.array([3.3e-4, 0.0, 0.01234567, 0.0])
    tip_row = truth.output("tip_position")
    srow = np.array([0.25, 0.0, 0.0, 0.0])
    plant = _c_plant(Ad, Bd[:, 0], tip_row, x0, quantum=q, dt=dt, strain_row=srow)
    m0, y0 = plant.sense((2e-7, -4e-7))
    tip0 = q * np.round((tip_row @ x0 + 2e-7) / q)
    base0 = q * np.round((x0[2] - 4e-7) / q)
    np.testing.assert_allclose(y0, [tip0 - base0, base0], rtol=0, atol=1e-15)
    assert m0[1] == 0.0 and m0[3] == 0.0
    assert plant.strain() == pytest.approx(0.25 * x0[0], rel=1e-15)
    plant.advance(3.0)
    x1 = plant.x
    m1, y1 = plant.sense()
    tip1, base1 = q * np.round(tip_row @ x1 / q), q * np.round(x1[2] / q)
    assert m1[3] == pytest.approx((base1 - base0) / dt, rel=1e-12)
    assert m1[1] == pytest.approx(((tip1 - base1) - (tip0 - base0)) / dt, rel=1e-12)


def test_c1_keeps_z_in_omega_on_the_one_mode_plant_with_adversarial_disturbance(hiwin):
    """Lemma 1 in closed loop: |Delta'| = d with the sign that pushes V up, exact state
    feedback; the inner law sampled at 25 kHz, where the sampled loop is close to the continuous
    theory (at the paper's 5 kHz it leaves Omega: tests/test_inner_sampled.py, N20)."""
    cfg = _exact(hiwin, modes=1, fs=25_000.0)
    r = simulate_c1(cfg, duration=2.0, target=parse_target("square:0,0.4@1"),
                    disturbance=parse_disturbance("adversarial", hiwin.disturbance_bound),
                    exact_velocity=True)
    assert r.design.certified
    assert np.all(np.isfinite(r.log["V"]))
    assert r.log["V"].max() <= r.design.c2
    assert np.all(np.abs(r.log["u"]) <= hiwin.stage.input_limit)
    X = hiwin.constraints.state
    for k in ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"):
        lo, hi = X.bounds(k)
        assert np.all((r.log[k] >= lo) & (r.log[k] <= hi)), k
    e = np.abs(r.log["tip_position"] - r.log["target"])
    assert e[(r.t > 0.6) & (r.t < 1.0)].max() < 1e-4      # settled within 0.6 s


def test_disturbance_and_target_specs():
    d = parse_disturbance("sine:2@5", 2.2)
    np.testing.assert_allclose(d.samples(np.array([0.05])), [2 * np.sin(2 * np.pi * 0.25)])
    assert parse_disturbance("adversarial", 2.2).adversarial == 2.2
    r = parse_disturbance("random:1", 2.2, seed=3).samples(np.linspace(0, 1, 1000))
    assert np.all(np.abs(r) <= 1) and np.ptp(r) > 1
    with pytest.raises(ValueError, match="--disturbance = 'sine:x'"):
        parse_disturbance("sine:x", 2.2)
    f = parse_target("square:0,0.4@15")
    assert f(0) == 0.4 and f(15.5) == 0.0 and f(31) == 0.4
    with pytest.raises(ValueError, match="--target"):
        parse_target("square:0@1")


def test_position_noise_is_seeded_and_shared_by_both_loops(hiwin):
    cfg = replace(hiwin, simulation=replace(hiwin.simulation, position_noise=2e-6, truth_modes=1))
    kw = dict(duration=0.2, target=parse_target("0.1"),
              disturbance=parse_disturbance("none", hiwin.disturbance_bound))
    a = simulate_c1(cfg, noise_seed=1, **kw)
    b = simulate_c1(cfg, noise_seed=1, **kw)
    c = simulate_c1(cfg, noise_seed=2, **kw)
    quiet = simulate_c1(replace(cfg, simulation=replace(cfg.simulation, position_noise=0.0)), **kw)
    np.testing.assert_array_equal(a.log["u"], b.log["u"])
    assert np.max(np.abs(a.log["u"] - c.log["u"])) > 1e-3
    assert np.max(np.abs(a.log["u"] - quiet.log["u"])) > 1e-3
    py = simulate_c1(cfg, noise_seed=1, engine="python", **kw)
    np.testing.assert_array_equal(py.log["u"], a.log["u"])


def _friction_cfg(cfg, coulomb):
    sim = replace(cfg.simulation, sensor_resolution=0.0, coulomb_friction=coulomb, truth_modes=1)
    return replace(cfg, simulation=sim)


def test_friction_reversals_on_the_one_c_call_equal_the_pieces(hiwin):
    """With the friction reversing within steps (a constant push against the move makes the
    stage stop and come back), the one-call loop and the per-sample composition stay
    bit-identical (one friction model, in C)."""
    cfg = _friction_cfg(hiwin, 5.0)
    cfg = replace(cfg, inner=replace(cfg.inner, estimator="differencing"))
    kw = dict(duration=0.2, target=parse_target("0.4"),
              disturbance=parse_disturbance("square:2.0@9", hiwin.disturbance_bound))
    c = simulate_c1(cfg, engine="c", **kw)
    py = simulate_c1(cfg, engine="python", **kw)
    v = c.log["base_velocity"][:300]
    assert np.any(v[1:] * v[:-1] < 0), "no reversal in the compared window"
    for key in ("u", "base_velocity", "tip_deflection_rate"):
        np.testing.assert_array_equal(c.log[key], py.log[key])


def test_friction_force_never_exceeds_the_coulomb_level(hiwin):
    """Seeded random states and drives: the force the friction model applies over a step,
    recovered from the state change, is at most F_c (the matched-disturbance bound the
    certificate relies on, docs/paper-notes.md N22), including steps in which the stage
    reverses; a stage only stops and holds when its drive is below F_c. The plant is the C
    one (TruthSimulator wraps flexbeam_plant_advance); the reference is the closed form
    x1 = Ad x0 + Bd (drive + f) with the recovered f."""
    from flexbeam.simulation.truth import TruthSimulator

    cfg = _friction_cfg(hiwin, 5.0)
    fc = 5.0 / hiwin.stage.force_constant
    rng = np.random.default_rng(11)
    reversals = stops = 0
    for _ in range(3000):
        x0 = rng.normal(size=4) * np.array([1e-4, 1e-2, 0.01, 0.0])
        x0[3] = rng.choice([-1, 1]) * 10 ** rng.uniform(-5, -2)
        ts = TruthSimulator(cfg, 2e-4, x0=x0)
        drive = rng.uniform(-10, 10)
        ts.step(drive)
        x1 = ts.x
        if ts.stuck:
            assert abs(drive) <= fc + 1e-15 or abs(x0[3]) < ts.stick_velocity
            assert x1[3] == 0.0
            stops += 1
            continue
        f = ts.Bd @ (x1 - ts.Ad @ x0 - ts.Bd * drive) / (ts.Bd @ ts.Bd)
        np.testing.assert_allclose(x1, ts.Ad @ x0 + ts.Bd * (drive + f), atol=1e-12)
        assert abs(f) <= fc * (1 + 1e-9), (drive, x0, f)
        if x1[3] * x0[3] < 0:
            reversals += 1
    assert reversals > 50 and stops > 10


@pytest.mark.parametrize("name", ["c2", "c3", "c4", "zvd", "ruckig"])
def test_baseline_laws_in_c_equal_their_python_commands(hiwin, name):
    """Every baseline runs on a C fast loop (C3, ZVD, Ruckig: flexbeam_pid_run; C4: the same
    with its strain term; C2: flexbeam_linear_run), its reference computed first; the
    controller's Python ``command`` stepping the same C plant is the reference. Exact sensors,
    no friction: agreement to rounding over the whole run (the laws' sums are ordered alike;
    numpy's dot products in C2 and C4's strain may round differently, 1e-16 relative). With
    the rig's quantum, friction and noise a rounding difference can flip a quantisation step
    or a stick decision (then the runs differ by a sensor quantum): agreement to rounding
    for the first 200 steps, then the same peaks."""
    from flexbeam.baselines import BASELINES
    from flexbeam.simulation.run import simulate_baseline

    kw = dict(duration=0.8, target=parse_target("0.3"),
              disturbance=parse_disturbance("square:1.5@7", hiwin.disturbance_bound))
    exact = replace(hiwin, simulation=replace(hiwin.simulation, sensor_resolution=0.0,
                                              coulomb_friction=0.0))
    c = simulate_baseline(exact, BASELINES[name](), engine="c", **kw)
    py = simulate_baseline(exact, BASELINES[name](), engine="python", **kw)
    assert np.abs(c.log["u"]).max() > 0.1
    for key in ("u", "tip_position", "tip_deflection_rate", "base_velocity"):
        a, b = c.log[key], py.log[key]
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9 * np.abs(b).max())
    np.testing.assert_array_equal(c.log["status"], py.log["status"])
    np.testing.assert_array_equal(c.log["status"] == 16,
                                  np.abs(c.log["u"]) > hiwin.stage.input_limit)

    rig = replace(hiwin, simulation=replace(hiwin.simulation, position_noise=2e-7))
    c = simulate_baseline(rig, BASELINES[name](), engine="c", noise_seed=3, **kw)
    py = simulate_baseline(rig, BASELINES[name](), engine="python", noise_seed=3, **kw)
    np.testing.assert_allclose(c.log["u"][:200], py.log["u"][:200], rtol=1e-9, atol=1e-9)
    for key in ("tip_deflection", "tip_deflection_rate", "base_velocity"):
        assert np.abs(c.log[key]).max() == pytest.approx(np.abs(py.log[key]).max(), rel=0.02)


def test_c4_strain_term_acts_and_engine_is_checked(hiwin):
    """C4's strain term changes the run (it is not the PD alone), and an unknown engine is
    refused."""
    from flexbeam.baselines import BASELINES, StrainFeedback
    from flexbeam.simulation.run import simulate_baseline

    kw = dict(duration=0.4, target=parse_target("0.3"), disturbance=parse_disturbance("none", 1.0))
    a = simulate_baseline(hiwin, BASELINES["c4"](), **kw)

    class NoStrain(StrainFeedback):
        kg = 0.0

    b = simulate_baseline(hiwin, NoStrain(), **kw)
    assert np.max(np.abs(a.log["u"] - b.log["u"])) > 1e-3
    with pytest.raises(ValueError, match="engine"):
        simulate_baseline(hiwin, BASELINES["c3"](), engine="fortran", **kw)


@pytest.mark.parametrize("name", ["c2", "c3", "c4", "zv", "zvd", "ruckig"])
def test_references_of_a_whole_run_equal_the_per_sample_ones(hiwin, name):
    """The simulator computes a baseline's reference for the whole run at once (profiles on
    arrays); it is bit-identical to asking the controller sample by sample, across target
    changes (a square wave, the second change before the first move ends)."""
    from flexbeam.baselines import BASELINES, Context
    from flexbeam.inner.design import design_inner

    design = design_inner(hiwin)
    ctx = Context(cfg=hiwin, design=design, dt=2e-4)
    t = 2e-4 * np.arange(12_000)
    f = parse_target("square:0.05,0.35@0.9")
    targets = np.array([f(tk) for tk in t])
    x0 = np.zeros(8)
    a, b = BASELINES[name](), BASELINES[name]()
    a.start(ctx, x0)
    b.start(ctx, x0)
    if name == "c2":
        many = a.setpoint_samples(t, targets)
        one = np.array([b.setpoint(tk, pk) for tk, pk in zip(t, targets)])
    else:
        many = a.reference_samples(t, targets)
        one = np.array([b.reference(tk, pk) for tk, pk in zip(t, targets)])
    assert np.ptp(many[:, 0] if many.ndim == 2 else many) > 0.2
    np.testing.assert_array_equal(many, one)


def test_targets_on_arrays_equal_the_targets_sample_by_sample():
    """``samples(t)`` of the square wave and the constant is their per-sample call, bit for
    bit, on the times of a 30 s run at 5 kHz (every switch of the square wave included)."""
    from flexbeam.simulation.targets import constant_target, parse_target

    t = np.arange(150_000) * 2e-4
    t = np.r_[t, 15.0, 30.0, np.nextafter(15.0, 0.0), 44.99999999]
    for target in (parse_target("square:0,0.4@15"), parse_target("square:-0.1,0.25@0.3"),
                   parse_target("0.2"), constant_target(0.137)):
        per_sample = np.array([target(x) for x in t])
        assert target.samples(t).tobytes() == per_sample.tobytes()
