"""The Youla filter on the innovation: config, basis, exact gradients, design, config text, CLI."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve

import tomllib

from flexbeam.config import ConfigError, load_config, parse_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.moves import MOVE_SIGNALS, move_certificate, move_family, move_limits
from flexbeam.inner.peak import sampled_loop
from flexbeam.inner.youla import (_vertex_model, _with_gains, youla_basis, youla_config_text,
                                  youla_design, youla_filter)

CERTIFIED = Path(__file__).resolve().parents[1] / "configs" / "hiwin-certified.toml"


def loads_config(text):
    return parse_config(tomllib.loads(text), source="test")


def _small(cfg, tip=(0.0,) * 5, base=(0.0,) * 5):
    s = replace(cfg.inner, youla_corners=(500.0, 50.0), youla_resonances=(72.5,),
                youla_gains_tip=tuple(tip), youla_gains_base=tuple(base))
    return replace(cfg, inner=s)


@pytest.fixture(scope="module")
def small():
    cfg = _small(load_config(CERTIFIED))
    des = design_inner(cfg)
    fam = move_family(cfg, des, distances=[0.05, 0.3])
    return cfg, des, fam


def test_the_basis_has_the_closed_form_dc_gains_and_stable_poles():
    """Each corner is a unit low-pass (DC gain 1); each resonance's two states have the DC
    gains of the continuous pair, -A_c^{-1} B_c (the ZOH keeps DC); all poles inside."""
    T = 2e-4
    zeta, w = 0.1, 72.5
    Ab, bb = youla_basis((500.0, 50.0), (w,), zeta, T)
    assert Ab.shape == (4, 4) and np.all(np.abs(np.linalg.eigvals(Ab)) < 1)
    dc = solve(np.eye(4) - Ab, bb)
    wd = w * np.sqrt(1 - zeta**2)
    Ac = np.array([[-zeta * w, -wd], [wd, -zeta * w]])
    assert dc[:2] == pytest.approx([1.0, 1.0], rel=1e-12)
    assert dc[2:] == pytest.approx(-solve(Ac, np.array([w, 0.0])), rel=1e-10)
    assert np.exp(-500.0 * T) == pytest.approx(Ab[0, 0], rel=1e-15)


def test_the_config_builds_the_filter_and_refuses_bad_keys():
    text = CERTIFIED.read_text()
    good = text + ""
    cfg = load_config(CERTIFIED)
    assert cfg.inner.youla_size == 0 and youla_filter(cfg.inner) is None
    lines = ("youla_corners = [500.0, 50.0]\nyoula_resonances = [72.5]\n"
             "youla_gains_tip = [1, 2, 3, 4, 5]\nyoula_gains_base = [6, 7, 8, 9, 10]\n")
    good = text.replace("[outer]", lines + "\n[outer]")
    c = loads_config(good)
    q = youla_filter(c.inner)
    assert q.n == 8 and list(q.D) == [1.0, 6.0, 0.0] and list(q.C) == [2, 3, 4, 5, 7, 8, 9, 10]
    assert design_inner(c).estimator.youla.n == 8
    # the feedforward: the basis once more, driven by u_r (input 3), gains on its states only
    c = loads_config(text.replace("[outer]", lines + "youla_gains_reference = [0.5, -1, 2, 3]"
                                  "\n[outer]"))
    q = youla_filter(c.inner)
    assert q.n == 12 and list(q.C[8:]) == [0.5, -1, 2, 3] and q.D[2] == 0.0
    assert np.array_equal(q.B[8:, 2], q.B[:4, 0]) and not np.any(q.B[8:, :2])
    assert not np.any(q.B[:8, 2]) and np.array_equal(q.A[8:, 8:], q.A[:4, :4])
    bad = [
        (lines + "youla_gains_reference = [1, 2, 3]\n", "inner.youla_gains_reference"),
        ("youla_gains_reference = [1, 2]\n", "inner.youla_gains_reference"),
        (lines.replace("[1, 2, 3, 4, 5]", "[1, 2, 3]"), "inner.youla_gains_tip"),
        (lines.replace("youla_gains_base = [6, 7, 8, 9, 10]\n", ""), "inner.youla_gains_tip"),
        ("youla_corners = [500.0]\n", "inner.youla_corners"),
        (lines.replace("[500.0, 50.0]", "[500.0, -50.0]"), "inner.youla_corners"),
        (lines + "youla_resonance_damping = 1.5\n", "inner.youla_resonance_damping"),
        # 41 states per signal: over the runtime's FLEXBEAM_MAX_YOULA_STATES = 120 for three
        ("youla_corners = [" + ", ".join(f"{10.0 + i}" for i in range(41)) + "]\n",
         "inner.youla_corners.*41 states per signal, must be <= 40"),
    ]
    for extra, key in bad:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace(r"\.*", ".*")):
            loads_config(text.replace("[outer]", extra + "\n[outer]"))
    from flexbeam import config as config_module, runtime

    assert 3 * config_module.MAX_YOULA_STATES == runtime.MAX_YOULA_STATES   # the C array holds all
    with pytest.raises(ConfigError, match=r"inner\.youla_gains_tip.*switching"):
        loads_config(good.replace('switching = "none"', 'switching = "paper"')
                     .replace("reference_budget = 1.6", ""))


@pytest.mark.parametrize("reference", [False, True])
def test_the_model_has_the_values_and_exact_derivatives_of_the_checks(small, reference):
    """At the iterate the convex model of each check equals the check, and its derivative in
    every gain (the convolution of the law-input response with the feature's response)
    equals a finite difference of the true check; also for the feedforward gains (the basis
    driven by u_r), on which only the moves' responses depend."""
    cfg, des, fam = small
    lim = {k: v[0] for k, v in move_limits(cfg, des).items()}
    names = [k for k in MOVE_SIGNALS if k in lim]
    P = 14 if reference else 10
    theta = np.random.default_rng(1).normal(0, 300, P)
    if reference:
        cfg = replace(cfg, inner=replace(cfg.inner, youla_gains_reference=(0.0,) * 4))
        theta[10:] = np.random.default_rng(4).normal(0, 0.05, 4)

    settle = (0.02, np.full(len(fam.plans), 1e-4)) if reference else None

    def models(th):
        _, d = _with_gains(cfg, des, th, 4)
        return _vertex_model(cfg, d, sampled_loop(cfg, d, (0.95, 1.05, 1.0)), fam, names, lim,
                             8000 if reference else 3000, 1000, 4, settle)

    zero = np.zeros(P)
    m0 = models(theta)
    assert [m.label.split("@")[0] for m in m0] == names + (["settling"] if reference else [])
    checked = 0
    for p in ((0, 3, 7, 10, 13) if reference else (0, 3, 7)):
        h = 1e-3 * max(1.0 if p < 10 else 0.01, abs(theta[p]))
        step = h * np.eye(P)[p]
        m1 = models(theta + step)
        for a, b in zip(m0, m1):
            va, ga = a.value(zero)
            if a.label.startswith("disturbance_estimate"):
                continue          # its peak is the tail bound of another move (not smooth)
            fd = (b.value(zero)[0] - va) / h
            assert fd == pytest.approx(ga[p], rel=2e-3, abs=1e-15), (a.label, p)
            # the model moved by the step predicts the true check to first order
            assert a.value(step)[0] == pytest.approx(b.value(zero)[0], rel=1e-6)
            checked += 1
    assert checked >= (35 if reference else 18)


def test_the_design_lowers_the_largest_check_and_the_certificate_agrees(small):
    """Three iterations on the nominal vertex lower the largest normalised check, and the
    move certificate of the resulting law (60000 samples and the tail bound) gives the same
    largest check within the design's truncation."""
    cfg, des, fam = small
    seen = []
    res = youla_design(cfg, des, iterations=3, horizon=20_000, family=fam,
                       vertices=[(1.0, 1.0, 1.0)], callback=seen.append)
    assert res.worst < res.start - 1e-3
    assert len(res.history) == 3 and res.spectral_radius < 1
    # the callback saw every accepted iterate, in decreasing order, the last one returned
    assert len(seen) == sum(h[3] for h in res.history) >= 1
    assert all(a.worst > b.worst for a, b in zip(seen, seen[1:]))
    assert seen[-1].worst == res.worst and seen[-1].settings == res.settings
    c2 = replace(cfg, inner=res.settings)
    d2 = design_inner(c2)
    cert = move_certificate(c2, d2, family=fam, vertices=[(1.0, 1.0, 1.0)])
    worst = max(c.value / c.limit for c in cert.checks if not c.name.startswith("stable"))
    assert worst == pytest.approx(res.worst, rel=2e-3)


def test_the_feedforward_alone_lowers_the_check_and_leaves_the_loop_as_it_was(small):
    """With ``feedback=False`` only the feedforward gains move: the loop's dynamics (its
    spectral radius, the disturbance's l1 norms) stay those of the start, the largest check
    decreases, and the certificate of the result agrees with the design's value."""
    cfg, des, fam = small
    res = youla_design(cfg, des, iterations=3, horizon=20_000, family=fam,
                       vertices=[(1.0, 1.0, 1.0)], corners=(500.0, 50.0), resonances=(72.5,),
                       reference=True, feedback=False)
    s = res.settings
    assert not any(s.youla_gains_tip) and not any(s.youla_gains_base)
    assert any(s.youla_gains_reference)
    assert res.worst < res.start - 1e-3
    c2 = replace(cfg, inner=s)
    d2 = design_inner(c2)
    rho = sampled_loop(cfg, des).spectral_radius
    assert sampled_loop(c2, d2).spectral_radius == pytest.approx(rho, rel=1e-12)
    cert = move_certificate(c2, d2, family=fam, vertices=[(1.0, 1.0, 1.0)])
    worst = max(c.value / c.limit for c in cert.checks if not c.name.startswith("stable"))
    assert worst == pytest.approx(res.worst, rel=2e-3)


def test_the_settling_error_of_the_moves_equals_the_signals_run_sample_by_sample(small):
    """`move_response(settle_after=)` gives, per move, the largest tip-position error
    |p_b - p_r + w| from that time after the plan's end on, as `move_signals` (the same loop
    run on one move) shows it; the design's settling model starts from the same value."""
    from flexbeam.inner.moves import move_response, move_signals

    cfg, des, fam = small
    _, d = _with_gains(cfg, des, np.random.default_rng(5).normal(0, 300, 10), 4)
    loop = sampled_loop(cfg, d)
    mr = move_response(cfg, d, fam, loop=loop, settle_after=0.03)
    for j, u in enumerate(fam.plans):
        s = move_signals(cfg, d, u, fam.sample_period, loop=loop)
        first = len(u) * round(fam.sample_period * d.sample_rate) + round(0.03 * d.sample_rate)
        e = s["base_position"] + s["tip_deflection"]
        assert mr.per_move["settling"][j] == pytest.approx(np.abs(e[first:]).max(), rel=1e-9)
    lim = {k: v[0] for k, v in move_limits(cfg, des).items()}
    names = [k for k in MOVE_SIGNALS if k in lim]
    limit = np.full(len(fam.plans), 1e-4)
    m = _vertex_model(cfg, d, loop, fam, names, lim, 2000, 500, 4, (0.03, limit))[-1]
    assert m.label.startswith("settling@")
    assert m.value(np.zeros(10))[0] == pytest.approx(mr.peaks["settling"] / 1e-4, rel=1e-9)


def test_the_config_text_keeps_every_other_line_and_loads_back(small):
    cfg, des, fam = small
    res = youla_design(cfg, des, iterations=0, horizon=2000, family=fam,
                       vertices=[(1.0, 1.0, 1.0)])
    res = replace(res, settings=replace(res.settings, youla_gains_tip=(1.5, 2, 3, 4, 5e5)))
    text = CERTIFIED.read_text()
    out = youla_config_text(text, res)
    assert out.count("youla_gains_tip") == 1
    again = youla_config_text(out, res)
    assert again == out
    c = loads_config(out)
    assert c.inner.youla_gains_tip == (1.5, 2.0, 3.0, 4.0, 5e5)
    assert c.inner.youla_corners == (500.0, 50.0)
    kept = [ln for ln in text.splitlines() if ln.strip()]
    assert all(ln in out.splitlines() for ln in kept)


def test_youla_design_refuses_a_switching_law():
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml")
    with pytest.raises(ValueError, match="switching"):
        youla_design(cfg, iterations=1)


def test_cli_youla_refuses_a_switching_config(tmp_path):
    hiwin = Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "design", str(hiwin), "--youla",
                        str(tmp_path / "out.toml")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "--youla needs" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out.toml").exists()


def test_the_stacked_models_equal_each_model(small):
    """The stacked evaluation of the design step gives each model's value and subgradient."""
    from flexbeam.inner.youla import _Models

    cfg, des, fam = small
    lim = {k: v[0] for k, v in move_limits(cfg, des).items()}
    names = [k for k in MOVE_SIGNALS if k in lim]
    _, d = _with_gains(cfg, des, np.random.default_rng(2).normal(0, 300, 10), 4)
    models = _vertex_model(cfg, d, sampled_loop(cfg, d), fam, names, lim, 2000, 500, 4)
    delta = np.random.default_rng(3).normal(0, 1e4, 10)
    vals, grads = _Models(models).values(delta)
    for m, v, g in zip(models, vals, grads):
        mv, mg = m.value(delta)
        assert v == pytest.approx(mv, rel=1e-12) and np.allclose(g, mg, rtol=1e-10, atol=0)


def test_cli_youla_writes_the_config_that_the_report_then_reads(tmp_path, monkeypatch,
                                                                capsys):
    """`design CONFIG --youla OUT`: the filter's config is written atomically and loads, and
    the design report that follows reads OUT (in-process, on a short design; the report
    itself is the `design` command's, tested elsewhere)."""
    import argparse

    from flexbeam import cli
    from flexbeam.inner import youla

    real = youla.youla_design

    checkpoints = []

    def short(cfg, iterations, reference, settling, progress, callback):
        assert settling == youla.DEFAULT_SETTLING        # --youla-reference's default

        def spy(res):                                    # OUT holds each accepted iterate
            callback(res)
            checkpoints.append(load_config(out).inner.youla_gains_tip
                               == res.settings.youla_gains_tip)

        des = design_inner(cfg)
        res = real(cfg, des, iterations=iterations, horizon=2000, head=500,
                   corners=(500.0, 50.0), resonances=(72.5,), reference=reference,
                   settling=settling,
                   family=move_family(cfg, des, distances=[0.05, 0.3]),
                   vertices=[(1.0, 1.0, 1.0)], callback=spy)
        spy(res)                       # as after an accepted step (this short one has none)
        return res

    monkeypatch.setattr(youla, "youla_design", short)
    out = tmp_path / "y.toml"
    args = argparse.Namespace(config=str(CERTIFIED), youla=str(out), youla_iterations=2,
                              youla_reference=True)
    c = cli._design_youla(args, load_config(CERTIFIED))
    assert checkpoints and all(checkpoints)
    err = capsys.readouterr().err
    assert "youla design: largest check / limit" in err and str(out) in err
    assert args.config == str(out)
    assert c.inner.youla_size == 4 and len(c.inner.youla_gains_tip) == 5
    assert len(c.inner.youla_gains_reference) == 4          # --youla-reference: designed too
    assert load_config(out).inner.youla_gains_base == c.inner.youla_gains_base
    assert [p.name for p in tmp_path.iterdir()] == ["y.toml"]        # no temporary left


def test_the_block_states_equal_the_sample_by_sample_run():
    from flexbeam.inner.youla import _states

    rng = np.random.default_rng(4)
    A = rng.normal(0, 0.3, (5, 5))
    B = rng.normal(0, 1, 5)
    sub = 4
    Ak, Bk = np.empty((sub, 5, 5)), np.empty((sub, 5))
    Ak[0], Bk[0] = np.eye(5), 0.0
    for i in range(1, sub):
        Ak[i], Bk[i] = A @ Ak[i - 1], A @ Bk[i - 1] + B
    u = rng.normal(0, 1, 7)
    X = _states(A, B, Ak, Bk, u)
    x, want = np.zeros(5), []
    for ui in np.repeat(u, sub):
        want.append(x)
        x = A @ x + B * ui
    assert np.allclose(X, np.array(want), rtol=1e-12, atol=1e-12)
