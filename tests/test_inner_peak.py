"""The l1 certificate of the sampled loop on the declared truth: its loop against the law, its peaks against simulation, its counterexample, disturbance files."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexbeam.config import CONSTRAINED_OUTPUTS, load_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.estimator import estimated_inner_step
from flexbeam.inner.law import law_parameters
from flexbeam.inner.youla import YoulaFilter, youla_basis
from flexbeam.inner.peak import (DEFAULT_HORIZON, _l1, counterexample, l1_certificate, loop_peaks,
                                 reference_mismatch_peak, sampled_loop,
                                 truth_vertices, worst_disturbance)
from flexbeam.model.plant import zoh
from flexbeam.simulation.closed_loop import simulate_c1
from flexbeam.simulation.disturbance import (FILE_HEADER, parse_disturbance,
                                             read_disturbance_file, write_disturbance_file)

from flexbeam.inner.peak import _truth

HIWIN = Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"


@pytest.fixture(scope="module")
def rig():
    cfg = load_config(HIWIN)
    return cfg, design_inner(cfg)


def _random_youla(rng, sample_rate, reference=False):
    """A Youla filter of random gains on a small basis (two corners, one resonance), on the
    innovations, and (``reference``) on u_r too."""
    Ab, bb = youla_basis((300.0, 3000.0), (72.5,), 0.2, 1.0 / sample_rate)
    nb = Ab.shape[0]
    ch = 3 if reference else 2
    B = np.zeros((ch * nb, 3))
    for i in range(ch):
        B[i * nb:(i + 1) * nb, i] = bb
    C = rng.normal(0, 50.0, 2 * nb)
    if reference:
        C = np.r_[C, rng.normal(0, 0.5, nb)]
    return YoulaFilter(A=np.kron(np.eye(ch), Ab), B=B, C=C, D=np.r_[rng.normal(0, 50.0, 2), 0])


@pytest.mark.parametrize("scale, delay, youla", [((1.0, 1.0, 1.0), 0, False),
                                                 ((0.9, 1.05, 1.1), 0, False),
                                                 ((0.9, 1.05, 1.1), 1, False),
                                                 ((0.9, 1.05, 1.1), 0, True),
                                                 ((1.1, 0.95, 1.0), 1, True),
                                                 ((0.9, 1.05, 1.1), 0, "reference"),
                                                 ((1.1, 0.95, 1.0), 1, "reference")])
def test_the_loop_equals_the_law_run_on_the_truth_with_the_clips_open(rig, scale, delay, youla):
    """The error-coordinate loop of `sampled_loop`, driven by the disturbance, the sensors'
    errors and the reference mismatch, reproduces the Python law (`estimated_inner_step`, clips
    and switching out of reach) run on the ZOH truth against the one-mode reference, sample
    for sample; also with the one-sample computation delay (the input applied one sample
    late, the filter predicting with it), and with a Youla filter on the innovation (and on
    the reference input: a feedforward filter)."""
    cfg, des = rig
    rng = np.random.default_rng(7)
    p = replace(law_parameters(des), c1=1e300, c2=2e300, integrator_bound=1e300)
    est = replace(des.estimator, modes_limit=1e300, input_limit=1e300, delay=delay,
                  youla=_random_youla(rng, des.sample_rate, youla == "reference")
                  if youla else None)
    des = replace(des, estimator=est)
    T = 1.0 / des.sample_rate
    tm = _truth(cfg, scale, 1.0)
    At, Bt = zoh(tm.A, tm.B, T)
    An, Bn = zoh(des.model.A, des.model.B, T)
    loop = sampled_loop(cfg, des, scale)
    N = 1500
    dist = rng.uniform(-1, 1, N) * des.disturbance_bound
    noise = rng.uniform(-0.5, 0.5, (N, 2)) * cfg.simulation.sensor_resolution
    u_r = np.repeat(rng.uniform(-3, 3, N // 25 + 1), 25)[:N]
    xt, xr, xp = np.zeros(At.shape[0]), np.zeros(An.shape[0]), np.zeros(est.n)
    e = np.zeros(loop.A.shape[0])
    B_d, B_q, B_ref = (loop.inputs[c][0] for c in ("disturbance", "quantisation",
                                                   "reference_mismatch"))
    rows = [loop.outputs[k] for k in CONSTRAINED_OUTPUTS]
    D_q = loop.feedthrough["quantisation"]
    worst = 0.0
    held = 0.0
    xi = None
    for k in range(N):
        y = np.array([tm.output("tip_deflection") @ xt, tm.output("base_position") @ xt]) \
            + noise[k]
        s = estimated_inner_step(p, est, xp, y, xr, u_r[k], u_held=held, youla_state=xi)
        xi = s.youla_state
        err_true = np.array([tm.output(n) @ xt - des.model.output(n) @ xr
                             for n in CONSTRAINED_OUTPUTS])
        err_loop = (loop.C @ e + D_q @ noise[k])[rows]
        law = (loop.C @ e + D_q @ noise[k])[loop.outputs["law_input"]]
        scale_ = np.array([1e-3, 1e-2, 1e-1, 1e-1])
        worst = max(worst, np.max(np.abs(err_true - err_loop) / scale_),
                    abs((s.u - u_r[k]) - law))
        m = np.r_[xr[[0, 1, 3]], u_r[k]]
        if delay:
            m = np.r_[m, (u_r[k - 1] if k else 0.0) - u_r[k]]
        e = loop.A @ e + B_d[:, 0] * dist[k] + B_q @ noise[k] + B_ref @ m
        xt = At @ xt + Bt[:, 0] * ((held if delay else s.u) + dist[k])
        held = s.u_held
        xr = An @ xr + Bn[:, 0] * u_r[k]
        xp = s.x_pred
    assert worst < 1e-9


def test_the_tail_bound_holds_and_is_small_over_the_default_horizon(rig):
    """Truncated sums plus the tail bound stay above the long sum (soundness), and over the
    default horizon the tail is below 1 % of the sum."""
    cfg, des = rig
    loop = sampled_loop(cfg, des)
    B, C, D = loop.inputs["disturbance"][0], loop.C, loop.feedthrough["disturbance"]
    long_exact, _ = _l1(loop.A, B, C, D, 60_000)
    short_exact, short_tail = _l1(loop.A, B, C, D, 3_000)
    assert np.all(short_exact + short_tail >= long_exact * (1 - 1e-12))
    assert np.any(short_exact < 0.9 * long_exact)          # the short sum alone is not enough
    exact, tail = _l1(loop.A, B, C, D, DEFAULT_HORIZON)
    assert np.all(tail <= 0.01 * exact + 1e-15)


def _l1_sample_by_sample(A, B, C, D, horizon, block):
    """The sums of `_l1` written out plainly: one product per sample (its former code)."""
    from scipy.linalg import solve_discrete_lyapunov

    total, X = np.abs(D).astype(float), B.copy()
    for _ in range(horizon):
        total += np.abs(C @ X)
        X = A @ X
    S = solve_discrete_lyapunov(np.linalg.matrix_power(A, block).T, np.eye(A.shape[0]))
    S = 0.5 * (S + S.T)
    gamma = np.sqrt(1.0 - 1.0 / np.linalg.eigvalsh(S)[-1])
    Si, R, acc = np.linalg.inv(S), C.copy(), np.zeros(C.shape[0])
    for _ in range(block):
        acc += np.sqrt(np.maximum(np.einsum("ij,ij->i", R @ Si, R), 0.0))
        R = R @ A
    xS = np.sqrt(np.maximum(np.einsum("ij,ij->j", X, S @ X), 0.0))
    return total, np.outer(acc, xS) / (1.0 - gamma)


@pytest.mark.parametrize("chunk", [1, 7, 250])
def test_the_chunked_l1_is_the_sample_by_sample_sum(rig, chunk):
    """`_l1` forms its outputs `chunk` samples per product and its tail rows by powers of A
    (N45): on the loop of hiwin-switching.toml and a horizon that is no
    multiple of the chunk, it equals the plain recursion within rounding."""
    cfg, des = rig
    loop = sampled_loop(cfg, des)
    for ch in ("disturbance", "quantisation"):
        B, D = loop.inputs[ch][0], loop.feedthrough[ch]
        ex, tl = _l1(loop.A, B, loop.C, D, 2_003, block=600, chunk=chunk)
        ref_ex, ref_tl = _l1_sample_by_sample(loop.A, B, loop.C, D, 2_003, 600)
        assert np.max(np.abs(ex - ref_ex) / ref_ex.max(axis=0)) < 1e-11, ch
        assert np.max(np.abs(tl - ref_tl) / ref_tl.max(axis=0)) < 1e-6, ch
        assert np.max(ex) > 0 and np.max(tl) > 0


def test_the_worst_sequence_reaches_the_l1_peak_and_the_shipped_peaks(rig):
    """The disturbance channel's peak of |w'| (an l1 norm) is reached by the sign sequence of
    `worst_disturbance` on the same linear loop (two computations of one number), and it is
    N29's 0.178 m/s nominal, 0.261 m/s at 0.9 of every frequency."""
    cfg, des = rig
    for scale, expected in (((1.0, 1.0, 1.0), 0.178), ((0.9, 0.9, 0.9), 0.261)):
        loop = sampled_loop(cfg, des, scale)
        peak = loop_peaks(loop, channels=("disturbance",))["tip_deflection_rate"]
        value = peak.by_channel["disturbance"].value
        assert value == pytest.approx(expected, rel=0.03)
        if scale[0] == 1.0:
            v = worst_disturbance(loop, "tip_deflection_rate", 6.0, des.sample_rate)
            B = loop.inputs["disturbance"][0][:, 0]
            c = loop.C[loop.outputs["tip_deflection_rate"]]
            x = np.zeros(loop.A.shape[0])
            for w in v[:-1]:
                x = loop.A @ x + B * w
            assert abs(c @ x) == pytest.approx(value, rel=0.01)
            assert abs(c @ x) <= value * (1 + 1e-9)


def test_the_shipped_design_is_not_certified_and_says_why(rig):
    cfg, des = rig
    cert = l1_certificate(cfg, des)
    assert len(truth_vertices(cfg)) == 3 and len(truth_vertices(cfg, combinations=True)) == 27
    assert not cert.certified
    names = {c.name.partition("@")[0] for c in cert.failed}
    # the rate leaves X - X' from the disturbance alone, and Delta_hat exceeds its clip
    assert {"tip_deflection_rate", "disturbance_estimate"} <= names
    stable = [c for c in cert.checks if c.name.startswith("stable")]
    assert len(stable) == 3 and all(c.ok for c in stable)


def test_the_counterexample_leaves_x_on_the_loop_as_it_runs(rig, tmp_path):
    """The worst disturbance of the nominal vertex, written to a file and replayed by the
    closed-loop simulator (the nonlinear law, friction, sensors, 3-mode truth) at rest,
    leaves X: the "not certified" verdict is not an artefact of the linear analysis."""
    cfg, des = rig
    ce = counterexample(cfg, des, duration=3.0)
    assert ce.signal == "tip_deflection_rate" and ce.linear_peak > 3 * ce.margin
    path = tmp_path / "ce.csv"
    write_disturbance_file(path, ce.values, ce.period)
    dist = parse_disturbance(f"file:{path}", cfg.disturbance_bound)
    assert np.array_equal(np.asarray(dist.values), ce.values)
    r = simulate_c1(cfg, duration=3.0, target=lambda t: 0.0, disturbance=dist, design=des)
    lo, hi = cfg.constraints.state.bounds("tip_deflection_rate")
    assert np.max(np.abs(r.log["tip_deflection_rate"])) > hi


def test_disturbance_files_are_checked(tmp_path):
    good = tmp_path / "d.csv"
    write_disturbance_file(good, [0.5, -0.5, 1.0], 0.0002)
    d = read_disturbance_file(good)
    assert d.kind == "file" and d.amplitude == 1.0 and d.parameter == pytest.approx(0.0002)
    t = np.array([0.0, 0.0001, 0.0002, 0.00045, 0.0006, 0.0007])
    assert list(d.samples(t)) == [0.5, 0.5, -0.5, 1.0, 0.0, 0.0]
    cases = {"header": "t,d\n0,1\n1,2\n", "numbers": f"{FILE_HEADER}\n0,1\n1,x\n",
             "finite": f"{FILE_HEADER}\n0,1\n1,nan\n", "grid": f"{FILE_HEADER}\n0,1\n1,2\n3,1\n",
             "start": f"{FILE_HEADER}\n1,1\n2,2\n", "short": f"{FILE_HEADER}\n0,1\n",
             "amplitude": f"{FILE_HEADER}\n0,1\n1,1e6\n"}
    for what, text in cases.items():
        p = tmp_path / f"{what}.csv"
        p.write_text(text)
        with pytest.raises(ValueError, match="disturbance file"):
            read_disturbance_file(p)
    with pytest.raises(ValueError, match="cannot be read"):
        read_disturbance_file(tmp_path / "missing.csv")
    slow = read_disturbance_file(good)
    with pytest.raises(ValueError, match="shorter than"):
        replace(slow, parameter=1e-5).check_sample_rate(5000.0)


def test_design_counterexample_option_checks_its_path(tmp_path):
    bad = tmp_path / "no" / "such" / "folder" / "ce.csv"
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "design", str(HIWIN),
                        "--counterexample", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "--counterexample" in r.stderr and "Traceback" not in r.stderr


def test_the_reference_mismatch_lp_is_reached_by_an_admissible_reference(rig):
    """The LP's maximising u_r, run through the one-mode reference and the loop in its
    absolute form (the Python law on the ZOH truth, clips open), keeps the reference inside X'
    on the planning grid and gives the LP's error at the last sample; the LP stays below the
    box bound of `loop_peaks` (a subset of its sequences)."""
    cfg, des = rig
    mp = reference_mismatch_peak(cfg, des, "tip_deflection_rate", horizon=0.4)
    assert 0 < mp.value <= mp.box_bound
    assert np.max(np.abs(mp.u_r)) <= des.reference_input_limit * (1 + 1e-9)
    p = replace(law_parameters(des), c1=1e300, c2=2e300, integrator_bound=1e300)
    est = replace(des.estimator, modes_limit=1e300, input_limit=1e300)
    T = 1.0 / des.sample_rate
    sub = int(round(cfg.outer.sample_period * des.sample_rate))
    tm = _truth(cfg, (1.0, 1.0, 1.0), 1.0)
    At, Bt = zoh(tm.A, tm.B, T)
    An, Bn = zoh(des.model.A, des.model.B, T)
    xt, xr, xp = np.zeros(At.shape[0]), np.zeros(An.shape[0]), np.zeros(est.n)
    Xp = cfg.constraints.reference
    for k, ur in enumerate(np.repeat(mp.u_r, sub)):
        if k % sub == 0:
            for name in ("tip_deflection", "tip_deflection_rate", "base_velocity"):
                lo, hi = Xp.bounds(name)
                assert lo - 1e-9 <= des.model.output(name) @ xr <= hi + 1e-9
        y = np.array([tm.output("tip_deflection") @ xt, tm.output("base_position") @ xt])
        s = estimated_inner_step(p, est, xp, y, xr, ur)
        xt = At @ xt + Bt[:, 0] * s.u
        xr = An @ xr + Bn[:, 0] * ur
        xp = s.x_pred
    err = tm.output("tip_deflection_rate") @ xt - des.model.output("tip_deflection_rate") @ xr
    assert abs(err) == pytest.approx(mp.value, rel=1e-6)


def test_a_declared_tip_mass_uncertainty_adds_vertices(rig, tmp_path):
    """With a tip mass and its declared uncertainty, every frequency vertex is checked at
    1 - dm, 1 and 1 + dm of the tip mass (the mass changes the loop)."""
    cfg, _ = rig
    heavy = replace(cfg, beam=replace(cfg.beam, tip_mass=0.05, tip_mass_uncertainty=0.2))
    des = design_inner(heavy)
    cert = l1_certificate(heavy, des, horizon=2000)
    stable = [c for c in cert.checks if c.name.startswith("stable")]
    assert len(stable) == 9 and sum("tip mass x0.8" in c.name for c in stable) == 3
    a = sampled_loop(heavy, des, tip_mass_scale=0.8).A
    b = sampled_loop(heavy, des, tip_mass_scale=1.2).A
    assert np.max(np.abs(a - b)) > 0
