"""The certificate over the moves the outer loop sends (inner/moves.py, docs/paper-notes.md N36)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flexbeam.config import ConfigError, load_config
from flexbeam.inner.design import design_inner
from flexbeam.inner.moves import (MOVE_SIGNALS, move_certificate, move_family, move_response,
                                  move_signals)
from flexbeam.inner.peak import sampled_loop
from flexbeam.outer.setup import planner_for
from flexbeam.simulation.closed_loop import simulate_c1
from flexbeam.simulation.disturbance import parse_disturbance
from flexbeam.simulation.targets import parse_target

ROOT = Path(__file__).resolve().parents[1]
LQG = ROOT / "configs" / "hiwin-lqg.toml"


@pytest.fixture(scope="module")
def lqg():
    cfg = load_config(LQG)
    return cfg, design_inner(cfg)


def _exact_sensors(cfg):
    """The truth of ``cfg`` with sensors 1e6 times finer and no friction: the linear loop."""
    return replace(cfg, simulation=replace(cfg.simulation, sensor_resolution=5e-13,
                                           coulomb_friction=0.0, position_noise=0.0))


@pytest.mark.parametrize("distance", [0.4, 0.137])
def test_move_signals_equal_the_loop_as_it_runs(lqg, distance):
    """The C closed loop (replanner, Kalman filter, law, 3-mode ZOH truth) on a move from rest,
    with sensors 1e6 times finer and no friction, equals the linear loop driven by the plan,
    one outer period later (the replanner's first period holds u_r = 0)."""
    cfg, design = lqg
    fine = _exact_sensors(cfg)
    planner, _ = planner_for(cfg, design=design)
    u = planner.minimum_time(planner.grid.rest_state(0.0), distance)
    lin = move_signals(cfg, design, u, planner.grid.Ts, settle=0.5)
    run = simulate_c1(fine, duration=1.2, target=parse_target(f"step:{distance}"),
                      disturbance=parse_disturbance("none", cfg.disturbance_bound),
                      design=design)
    shift = int(round(cfg.outer.period * cfg.inner.sample_rate))
    n = min(lin["time"].size, run.t.size - shift) - 1
    for key, scale in (("tip_deflection", 5e-3), ("tip_deflection_rate", 0.08),
                       ("base_velocity", 2.0), ("input", 10.0)):
        sim = run.log["u_applied" if key == "input" else key][shift:shift + n]
        err = np.max(np.abs(sim - lin[key][:n]))
        assert err < 1e-6 * scale, (key, err)
    # a mutation (the reference's share of w' left out) is far off
    rows = sampled_loop(cfg, design).reference_rows
    assert np.any(rows["tip_deflection_rate"] != 0)


@pytest.mark.parametrize("seed", [0, 1])
def test_move_signals_at_a_random_frequency_point(lqg, seed):
    """Seeded: a random length and a random frequency point inside the declared +-10 % per
    mode; the C closed loop on that truth (nominal design, exact sensors, no friction) equals
    the linear loop of the move certificate at that scale."""
    cfg, design = lqg
    rng = np.random.default_rng(seed)
    distance = float(rng.uniform(0.01, 0.4))
    scale = tuple(rng.uniform(0.9, 1.1, 3))
    om = tuple(w * s for w, s in zip(cfg.beam.measured_frequencies, scale))
    truth = _exact_sensors(replace(cfg, beam=replace(cfg.beam, measured_frequencies=om)))
    planner, _ = planner_for(cfg, design=design)
    u = planner.minimum_time(planner.grid.rest_state(0.0), distance)
    lin = move_signals(cfg, design, u, planner.grid.Ts, scale=scale, settle=0.3)
    run = simulate_c1(truth, duration=1.0, target=parse_target(f"step:{distance}"),
                      disturbance=parse_disturbance("none", cfg.disturbance_bound),
                      design=design)
    shift = int(round(cfg.outer.period * cfg.inner.sample_rate))
    n = min(lin["time"].size, run.t.size - shift) - 1
    for key, scale_ in (("tip_deflection_rate", 0.08), ("input", 10.0)):
        sim = run.log["u_applied" if key == "input" else key][shift:shift + n]
        assert np.max(np.abs(sim - lin[key][:n])) < 1e-6 * scale_, key


def test_tail_bound_holds_and_is_used(lqg):
    """Peaks with a short settling window (then the tail bound) are at least the peaks of a
    long exact run (a bound, however short the window), and with the default window of 1 s
    the bound adds less than 0.1 % of each signal's limit."""
    cfg, design = lqg
    fam = move_family(cfg, design, distances=[0.05, 0.4])
    long = move_response(cfg, design, fam, settle=3.0)
    for settle in (0.02, 0.1, 0.2):
        short = move_response(cfg, design, fam, settle=settle)
        for k in MOVE_SIGNALS:
            assert short.peaks[k] >= long.peaks[k] * (1 - 1e-12), (settle, k)
    default = move_response(cfg, design, fam)
    limits = {"tip_deflection": 5e-3, "tip_deflection_rate": 0.08, "base_position": 0.04,
              "base_velocity": 2.05, "input": 10.0, "law_input": 10.0,
              "disturbance_estimate": 2.4, "mode_damping": 2.0}
    for k in MOVE_SIGNALS:
        assert 0 <= default.peaks[k] - long.peaks[k] < 1e-3 * limits[k], k


def test_family_is_mirror_symmetric_and_affine_where_the_active_set_holds(lqg):
    """A move of -s plans -u (mirror), and between two lengths with the same horizon and active
    set the plan is affine in the length (checked at the midpoint)."""
    cfg, design = lqg
    planner, _ = planner_for(cfg, design=design)
    g = planner.grid
    u = planner.minimum_time(g.rest_state(0.0), 0.2)
    planner.reset()
    v = planner.minimum_time(g.rest_state(0.3), 0.1)
    assert np.max(np.abs(u + v)) < 1e-7
    fam = move_family(cfg, design, distances=np.linspace(0.3, 0.302, 21))
    pairs = np.flatnonzero(fam.affine)
    assert pairs.size > 0
    i = int(pairs[0])
    s0, s1 = fam.distances[i], fam.distances[i + 1]
    planner.reset()
    mid = planner.minimum_time(g.rest_state(0.0), 0.5 * (s0 + s1))
    assert mid.size == fam.plans[i].size
    assert np.max(np.abs(mid - 0.5 * (fam.plans[i] + fam.plans[i + 1]))) < 1e-8
    # and the active set is recomputed, not assumed: different horizons are never affine
    assert not np.any(fam.affine[fam.horizons[1:] != fam.horizons[:-1]])


def test_reach_is_where_the_checks_turn(lqg):
    """The reach d* is affine bookkeeping of the checks: with d = 0.99 d* every check holds,
    with d = 1.01 d* one fails."""
    cfg, design = lqg
    fam = move_family(cfg, design, spacing=0.05)
    three = [(1.0, 1.0, 1.0), (0.9, 0.9, 0.9), (1.1, 1.1, 1.1)]
    cert = move_certificate(cfg, design, family=fam, horizon=20000, vertices=three)
    r = cert.disturbance_reach
    assert 0 < r < cfg.disturbance_bound
    assert not cert.certified
    lo = move_certificate(cfg, replace(design, disturbance_bound=0.99 * r), family=fam,
                          horizon=20000, vertices=three)
    hi = move_certificate(cfg, replace(design, disturbance_bound=1.01 * r), family=fam,
                          horizon=20000, vertices=three)
    assert lo.certified and not hi.certified
    assert abs(lo.disturbance_reach - r) < 1e-9 * r


def test_reference_budget_config(tmp_path):
    """[inner] reference_budget sets the planner's budget of a linear law, and is refused for
    the switching law (whose budget follows from Lemma 1)."""
    text = LQG.read_text()
    p = tmp_path / "b.toml"
    p.write_text(text.replace("switching = \"none\"", "switching = \"none\"\nreference_budget = 2.5"))
    d = design_inner(load_config(p))
    assert d.reference_input_limit == 2.5
    p.write_text(text.replace("switching = \"none\"", "switching = \"one_step\"\nreference_budget = 2.5"))
    with pytest.raises(ConfigError, match="reference_budget.*switching"):
        load_config(p)
    p.write_text(text.replace("switching = \"none\"", "switching = \"none\"\nreference_budget = 12"))
    from flexbeam.inner.design import DesignError
    with pytest.raises(DesignError, match="reference_budget = 12"):
        design_inner(load_config(p))


def test_design_json_has_the_move_certificate():
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "design", str(LQG), "--json",
                        "--limits", "--limit-horizon", "30"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1
    out = json.loads(r.stdout)
    pl = out["performance_limit"]
    assert pl["signal"] == "tip_deflection_rate" and pl["horizon"] == 30
    assert 0 < pl["lower_bound"] < pl["law_peak"]["disturbance"] + pl["law_peak"]["quantisation"]
    mc = out["move_certificate"]
    assert mc["certified"] is False
    assert 0 < mc["disturbance_reach"] < mc["disturbance_bound"]
    assert any(c["name"].startswith("tip_deflection_rate@") and not c["ok"] for c in mc["checks"])


def test_twoloop_certify_names_its_references():
    import flexbeam

    c1 = flexbeam.TwoLoop.from_config(LQG)
    with pytest.raises(ValueError, match="references = 'every'"):
        c1.certify(references="every")


CERTIFIED = ROOT / "configs" / "hiwin-certified.toml"
DEFAULT = ROOT / "configs" / "hiwin.toml"


def _replay(cfg, design, ce, path):
    from flexbeam.simulation.disturbance import write_disturbance_file

    write_disturbance_file(path, ce.values, ce.period)
    run = simulate_c1(cfg, duration=ce.lead + 1.0, target=parse_target(ce.target),
                      disturbance=parse_disturbance(f"file:{path}", cfg.disturbance_bound),
                      design=design)
    return np.abs(run.log["tip_deflection_rate"])


def test_the_move_counterexample_reaches_its_linear_peak(tmp_path):
    """On the truth with exact sensors and no friction, the worst disturbance on the worst move
    drives w' to the linear loop's peak (the move's share plus the disturbance's l1 peak,
    reached after its 2 s lead): the certificate's w' bound is attained but for the quantum."""
    from flexbeam.inner.moves import move_counterexample

    cfg = load_config(CERTIFIED)
    design = design_inner(cfg)
    fine = _exact_sensors(cfg)
    fam = move_family(cfg, design, distances=[0.02, 0.2, 0.4])
    ce = move_counterexample(fine, design, family=fam)
    w = _replay(fine, design, ce, tmp_path / "ce.csv")
    k = int(round(ce.peak_time / ce.period))
    assert w[k] == pytest.approx(ce.linear_peak, rel=1e-6)
    assert w.max() == pytest.approx(ce.linear_peak, rel=1e-6)
    cert = move_certificate(cfg, design, family=fam, horizon=20000, vertices=[(1.0, 1.0, 1.0)])
    nominal = next(c for c in cert.checks if c.name == "tip_deflection_rate@1x1x1")
    assert ce.linear_peak <= nominal.value <= ce.linear_peak * 1.2   # + the quantum's share


@pytest.mark.parametrize("config,leaves", [(LQG, True), (CERTIFIED, False)])
def test_the_move_counterexample_on_the_loop_as_it_runs(tmp_path, config, leaves):
    """The nominal move counterexample replayed on the loop as it runs (3-mode truth, 5 N
    friction, 0.5 um sensors), on the grid of lengths of session 8 (multiples of 5 mm and five
    short moves): hiwin-lqg.toml, not certified, leaves X (measured 0.0899 m/s, 5 samples);
    hiwin-certified.toml stays inside (0.0541 m/s)."""
    from flexbeam.inner.moves import move_counterexample

    from flexbeam.outer.setup import planner_for

    cfg = load_config(config)
    design = design_inner(cfg)
    g = planner_for(cfg, design=design)[0].grid
    span = float(g.upper[2] - g.lower[2])
    n = int(np.ceil(span / 0.005 - 1e-9))
    grid = np.r_[1e-4, 3e-4, 1e-3, 2e-3, 3.5e-3, np.linspace(span / n, span, n)]
    ce = move_counterexample(cfg, design, family=move_family(cfg, design, distances=grid))
    w = _replay(cfg, design, ce, tmp_path / "ce.csv")
    assert (np.sum(w > 0.08) > 0) == leaves
    assert w.max() == pytest.approx(ce.linear_peak, rel=0.05)


def test_the_default_config_is_certified_and_plans_the_demo_move_in_0_50_s():
    """Issue 11, N44: configs/hiwin.toml (the LQG law on the 3-mode Kalman filter plus a
    designed Youla filter, 37 basis states on each innovation and on u_r) is certified on the
    declared truth over the moves the outer loop sends: every check below its limit at every
    vertex, stable, the reach above d. It plans the demo move (0 -> 0.4 m) in 0.50 s, against
    hiwin-certified.toml's 0.75 s."""
    from flexbeam.inner.report import design_report
    from flexbeam.outer.setup import planner_for

    cfg = load_config(DEFAULT)
    rep = design_report(cfg)
    assert rep.design.estimator.youla.n == 111            # 37 basis states x 3 inputs
    assert cfg.inner.youla_gains_reference is not None
    assert rep.certified and rep.moves.certified
    assert rep.moves.disturbance_reach > cfg.disturbance_bound
    worst = max((c for c in rep.moves.checks if not c.name.startswith("stable")),
                key=lambda c: c.value / c.limit)
    assert worst.value / worst.limit < 1.0
    assert all(c.value < 1.0 for c in rep.moves.checks if c.name.startswith("stable"))
    # `flexbeam design`'s first line says a grid verdict's scope (every length: --exact-moves)
    head = rep.text(str(DEFAULT)).splitlines()[0]
    assert "CERTIFIED" in head and "not proven between them: --exact-moves" in head
    times = []
    for c in (cfg, load_config(CERTIFIED)):
        planner, _ = planner_for(c)
        times.append(planner.solve(planner.grid.rest_state(0.0), 0.4).t_f)
    assert times == pytest.approx([0.50, 0.75], abs=1e-9)


@pytest.mark.parametrize("disturbance", ["none", "adversarial", "square:2.2222222222222223@25"])
def test_the_default_config_on_the_rig_as_it_runs(disturbance):
    """Issue 11's runs of `flexbeam simulate configs/hiwin.toml --controller c1` (the demo's
    square wave 0 -> 0.4 m, 3-mode truth, 5 N friction, 0.5 um sensors, 2 s): no sample
    outside X and no saturation, with no disturbance, the greedy adversary, and the square
    wave of size d at the frequency the falsification search finds worst (25 Hz); at most
    15 % of the input's energy above 150 Hz; with no disturbance it settles within 0.55 s."""
    from flexbeam.cli import main

    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["simulate", str(DEFAULT), "--controller", "c1", "--duration", "2",
                     "--disturbance", disturbance, "--json"]) == 0
    m = json.loads(buf.getvalue())
    assert sum(m["violations"].values()) == 0 and m["saturated_samples"] == 0
    assert m["high_frequency_share"] <= 0.15
    if disturbance == "none":
        assert m["settling_time"] <= 0.55


@pytest.mark.slow
def test_hiwin_certified_at_every_frequency_combination():
    """The verdict of hiwin-certified.toml holds at all 27 combinations of the per-mode
    frequency ends, not only at nominal / all-low / all-high (the mixed corners give larger
    w' than the all-low and all-high vertices: N36)."""
    cfg = load_config(CERTIFIED)
    design = design_inner(cfg)
    cert = move_certificate(cfg, design, combinations=True, horizon=20000)
    assert len(cert.responses) == 27
    assert cert.certified and cert.disturbance_reach > cfg.disturbance_bound


def test_every_short_move_exactly_refuses_the_first_tuning():
    """N36: over every length up to 3 mm (the plan's critical regions, not a grid), the first
    tuning of hiwin-certified.toml (X' w' 0.014 m/s, budget 1.8 V) leaves X's w' bound at the
    x1.1 vertex through a sub-millimetre move that the 5 mm grid and its short lengths miss;
    the shipped tuning (0.011 m/s, 1.6 V) holds there."""
    from flexbeam.inner.moves import exact_move_family

    text = CERTIFIED.read_text()
    first = (text.replace("tip_deflection_rate = [-0.011, 0.011]", "tip_deflection_rate = [-0.014, 0.014]")
             .replace("reference_budget = 1.6 ", "reference_budget = 1.8 "))
    assert first != text
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "first.toml"
        p.write_text(first)
        verdicts = {}
        for name, path in (("first", p), ("shipped", CERTIFIED)):
            cfg = load_config(path)
            design = design_inner(cfg)
            fam = exact_move_family(cfg, design, s_max=3e-3)
            assert fam.exact and fam.gap < 1e-7 and fam.distances.size > 20
            top = [(1.1, 1.1, 1.1)]
            cert = move_certificate(cfg, design, family=fam, horizon=20000, vertices=top)
            rate = next(c for c in cert.checks if c.name == "tip_deflection_rate@1.1x1.1x1.1")
            verdicts[name] = rate.ok
            if name == "first":                                           # the 5 mm grid
                grid = move_certificate(cfg, design, horizon=20000, vertices=top)
                assert grid.certified and not rate.ok
    assert verdicts == {"first": False, "shipped": True}


def test_simulate_says_a_linear_law_claims_no_omega(capsys):
    """`flexbeam simulate` reports V/c2 of a linear law (switching = none) for the record
    only: such a law claims no invariant set (N31); the switching law's line keeps Omega."""
    from flexbeam.cli import main

    assert main(["simulate", str(CERTIFIED), "--controller", "c1", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "claims no Omega" in out and "(Omega: V <= c2)" not in out
    # the replanner's periods after the first (whose u_r is 0): 0.2 s / T - 1, timed
    import re

    got = re.search(r"replanner: (\d+) outer periods after the first \(u_r = 0\), wall time a "
                    r"period: median ([0-9.e+-]+) ms, max ([0-9.e+-]+) ms, (\d+) over 5 ms", out)
    assert got and int(got[1]) == round(0.2 / load_config(CERTIFIED).outer.period) - 1
    assert 0 < float(got[2]) <= float(got[3]) and int(got[4]) <= int(got[1])
    from flexbeam.solver_builds import daqp_build

    assert f"(this machine, this run; {daqp_build()})" in out and "; DAQP " in out
    assert main(["simulate", str(CERTIFIED.parent / "hiwin-switching.toml"), "--controller", "c1",
                 "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "(Omega: V <= c2)" in out and "claims no Omega" not in out


def test_the_family_in_one_batch_is_each_move_run_alone():
    """N45: `move_response` runs every move of the family at once, each column stopping after
    its own plan and settling window. Every per-move peak (the signals, the settling error)
    equals a run of that move alone within rounding, for moves of different plan lengths
    (the longest and the shortest of the grid and three between)."""
    cfg = load_config(CERTIFIED)
    design = design_inner(cfg)
    fam = move_family(cfg, design)
    order = np.argsort([len(u) for u in fam.plans], kind="stable")
    pick = sorted({int(order[0]), int(order[-1]), *(int(order[k]) for k in (5, 40, 90))})
    assert len({len(fam.plans[j]) for j in pick}) >= 4
    loop = sampled_loop(cfg, design)
    full = move_response(cfg, design, fam, loop=loop, settle_after=0.05)
    for j in pick:
        one = replace(fam, distances=fam.distances[[j]], plans=(fam.plans[j],))
        alone = move_response(cfg, design, one, loop=loop, settle_after=0.05)
        for k, v in alone.per_move.items():
            scale = max(float(np.max(np.abs(full.per_move[k]))), 1e-30)
            assert abs(full.per_move[k][j] - v[0]) <= 1e-10 * scale, (j, k)


@pytest.mark.slow
def test_the_default_config_at_every_short_length():
    """Session 13 (N46): the default's filter was redesigned with short lengths in its design
    family, after session 12 found a 6.3 mm move that drove w' 17 % over X's bound between
    the grid's lengths. Over every length from 1 um to s_max (the plan's critical regions,
    both ends of each: the peak over a piece is at an end), at every vertex: w' and every
    other check but the input hold; the input still exceeds u_M, by less than 2 %, and
    only on moves shorter than 0.1 mm (N46; at every length up to 0.41 m the input reaches
    11.26 V: not certified). s_max is 7 mm: it holds the 6.3 mm and 3.6 mm moves of sessions
    12 and 13. The grid still has no length within 0.5 mm of 6.25 mm, and the former filter
    fails there."""
    from flexbeam.inner.moves import exact_move_family

    cfg = load_config(DEFAULT)
    design = design_inner(cfg)
    assert np.min(np.abs(move_family(cfg, design).distances - 6.25e-3)) > 0.5e-3
    s_max = 7e-3
    fam = exact_move_family(cfg, design, s_max=s_max)
    assert fam.exact and fam.gap < 1e-7 and fam.distances[-1] == pytest.approx(s_max)
    # all 9 vertices in the full tier; reduced, nominal and three corners (w' and the input
    # fail on them in session 12, the input in session 13)
    from conftest import slow_scale

    tops = None if slow_scale() >= 1 else [(1, 1, 1), (0.9, 0.9, 0.9), (1.1, 0.9, 1.1),
                                           (1.1, 1.1, 1.1)]
    cert = move_certificate(cfg, design, family=fam, vertices=tops)
    assert len(cert.responses) == (9 if tops is None else len(tops))
    failed = cert.failed
    assert failed and all(c.name.startswith("input@") for c in failed)
    assert max(c.value / c.limit for c in failed) < 1.02
    for mr in cert.responses:
        if f"input@{'x'.join(f'{v:g}' for v in mr.scale)}" in {c.name for c in failed}:
            assert mr.at["input"] < 1e-4
    # the filter of session 12 (tests/data/hiwin-session12.toml), certified on the same grid,
    # fails at 6.25 mm: w' over X's bound by more than 5 % at 1.1/0.9/1.1
    old = load_config(ROOT / "tests" / "data" / "hiwin-session12.toml")
    old_design = design_inner(old)
    one = move_family(old, old_design, distances=[6.25e-3])
    bad = move_certificate(old, old_design, family=one, vertices=[(1.1, 0.9, 1.1)])
    rate = next(c for c in bad.checks if c.name.startswith("tip_deflection_rate@"))
    assert not bad.certified and rate.value > 1.05 * rate.limit
