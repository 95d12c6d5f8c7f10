"""Identification (issue 18): excitation, log format, stage least squares, FRF, modal fit."""

import json
import math
import tomllib

import numpy as np
import pytest

from conftest import CONFIGS, slow_scale

from flexbeam import load_config, parse_config
from flexbeam.cli import main
from flexbeam.identify import (ExcitationError, LogError, excitation, identify, periodic_frf,
                               read_log, run_excitation, write_log)
from flexbeam.identify.excitation import read_excitation, write_excitation
from flexbeam.identify.frf import excited_lines
from flexbeam.identify.modal import modal_response
from flexbeam.model.beam import beam_modes

SIGNALS = ("chirp", "multisine", "prbs")


def _prior():
    """The HIWIN config as the prior of a user who expects 1 % damping (9 s periods)."""
    raw = tomllib.loads((CONFIGS / "hiwin-switching.toml").read_text())
    raw["beam"]["damping_ratios"] = [0.01]
    return parse_config(raw, "hiwin-switching.toml with 1 % damping")


@pytest.fixture(scope="module")
def prior():
    return _prior()


@pytest.fixture(scope="module")
def truth():
    return load_config(CONFIGS / "identify-truth.toml")


def _true_values(truth):
    bm = beam_modes(truth.beam, truth.stage, 3)
    return {"omega": bm.omega, "zeta": bm.damping, "participation": bm.phi_tip * bm.Mq,
            "k_over_mass": truth.stage.force_constant / bm.Mb,
            "b_over_mass": truth.stage.viscous_friction / bm.Mb,
            "coulomb_over_mass": truth.simulation.coulomb_friction / bm.Mb}


@pytest.fixture(scope="module")
def runs(prior, truth):
    out = {}
    for sig in SIGNALS:
        exc = excitation(prior, sig)
        log = run_excitation(truth, exc, seed=11)
        out[sig] = (exc, log, identify(log, 3, prior))
    return out


# ---------------------------------------------------------------------- the figures
@pytest.mark.parametrize("signal", SIGNALS)
def test_truth_recovered(runs, truth, signal):
    """3 modes, friction, quantisation, noise: omega within 1 %, zeta within 30 %, k/M_b and
    b/M_b within 3 % (measured: far inside, see docs/paper-notes.md)."""
    _, _, ident = runs[signal]
    tv = _true_values(truth)
    for i in range(3):
        assert abs(ident.omega[i].value / tv["omega"][i] - 1) < 0.01, (i, ident.omega[i])
        assert abs(ident.zeta[i].value / tv["zeta"][i] - 1) < 0.30, (i, ident.zeta[i])
        assert abs(ident.participation[i].value / tv["participation"][i] - 1) < 0.30
    assert abs(ident.k_over_mass.value / tv["k_over_mass"] - 1) < 0.03
    assert abs(ident.b_over_mass.value / tv["b_over_mass"] - 1) < 0.03
    assert abs(ident.coulomb_over_mass.value / tv["coulomb_over_mass"] - 1) < 0.10
    # the FRF variances are right when the model is: chi2/nu about 1
    assert 0.5 < ident.modal.chi2_reduced < 2.0


@pytest.mark.parametrize("signal", SIGNALS)
def test_n4sid_agrees(runs, signal):
    """An independent method (N4SID of nfoursid, time domain, no FRF, no starting values) on
    the same log: the modal frequencies agree with flexbeam's within 1 % (measured: 1e-4),
    the damping ratios within 10 %."""
    from flexbeam.identify.subspace import n4sid_modes

    _, log, ident = runs[signal]
    om, ze = n4sid_modes(log, 3)
    fb = np.array([e.value for e in ident.omega])
    assert np.all(np.abs(om / fb - 1) < 0.01), (om, fb)
    fz = np.array([e.value for e in ident.zeta])
    assert np.all(np.abs(ze / fz - 1) < 0.10), (ze, fz)


def test_frf_exact_on_a_linear_truth(prior):
    """No friction, no quantum, no noise: the H1 estimate of base -> tip equals the closed
    form (6) at the excited lines (the model and the estimator checked against each other
    with nothing to average; near the anti-resonance at 1040 rad/s, |G| ~ 0.003, the
    relative error of the remaining transient is larger and not counted)."""
    raw = tomllib.loads((CONFIGS / "identify-truth.toml").read_text())
    raw["simulation"].update(coulomb_friction=0.0, sensor_resolution=0.0, position_noise=0.0)
    lin = parse_config(raw)
    exc = excitation(prior, "multisine", periods=4)
    log = run_excitation(lin, exc)
    fr = periodic_frf(log, log.base_position - log.p_ref, log.tip_deflection)
    bm = beam_modes(lin.beam, lin.stage, 3)
    G = modal_response(fr.omega, bm.omega, bm.damping, bm.phi_tip * bm.Mq)
    err = np.abs(fr.value / G - 1)[np.abs(G) > 0.05]
    assert np.median(err) < 1e-3 and np.max(err) < 0.01, (np.median(err), np.max(err))


def test_frf_is_welch_with_a_period_window(runs):
    """periodic_frf equals the ratio of scipy.signal.csd cross spectra (boxcar window of one
    period, no overlap) on the averaged part of the log (the base without the carrier)."""
    from scipy.signal import csd

    _, log, ident = runs["chirp"]
    P, a0 = log.period_samples, log.analysis_start
    seg = slice(a0, a0 + log.periods * P)
    kw = dict(fs=log.sample_rate, window="boxcar", nperseg=P, noverlap=0, detrend=False)
    _, Srw = csd(log.r[seg], log.tip_deflection[seg], **kw)
    _, Srp = csd(log.r[seg], (log.base_position - log.p_ref)[seg], **kw)
    lines = excited_lines(log)
    ours = ident.responses["base_to_tip"].value
    assert np.allclose(ours, (Srw / Srp)[lines], rtol=1e-9)


# ----------------------------------------------------------------------------- excitation
def test_excitation_model_check_holds_on_the_model(prior):
    """The default amplitude keeps the model within X: played on the prior itself (its
    truth: 3 modes, friction) the peaks stay inside the state box and u_M."""
    exc = excitation(prior, "prbs", periods=4)
    log = run_excitation(prior, exc)
    X = prior.constraints.state
    assert np.max(np.abs(log.tip_deflection)) < X.tip_deflection[1]
    assert np.max(np.abs(log.u)) < prior.stage.input_limit
    assert exc.peaks["tip_deflection_rate"][0] <= exc.peaks["tip_deflection_rate"][1]


def test_excitation_refuses_with_numbers(prior):
    with pytest.raises(ExcitationError, match=r"tip_deflection_rate\| reaches .* > its X "
                                              r"bound 0.08 m/s.*largest amplitude"):
        excitation(prior, "multisine", amplitude=5.0, periods=4)
    with pytest.raises(ExcitationError, match="--signal = 'sweep'"):
        excitation(prior, "sweep")
    with pytest.raises(ExcitationError, match="--band = 30,20"):
        excitation(prior, "chirp", band=(30, 20))
    with pytest.raises(ExcitationError, match="--duration = 40.0 s: too short"):
        excitation(prior, "chirp", duration=40.0)


def test_excitation_file_round_trip(prior, tmp_path):
    exc = excitation(prior, "chirp", periods=4)
    write_excitation(exc, tmp_path / "e.csv")
    back = read_excitation(tmp_path / "e.csv")
    assert np.array_equal(back.voltage, exc.voltage)
    assert np.array_equal(back.reference, exc.reference)
    assert (back.period_samples, back.analysis_start, back.signal) == (
        exc.period_samples, exc.analysis_start, exc.signal)


# -------------------------------------------------------------------------------- the log
def _small_log():
    """A valid synthetic log: 1 kHz, 1 s periods, 4 periods."""
    from flexbeam.identify.log import RigLog

    fs, P = 1000.0, 1000
    n = 5 * P
    t = np.arange(n) / fs
    r = 0.1 * np.sin(2 * np.pi * 5 * t)
    return RigLog(t=t, u=r.copy(), r=r, p_ref=np.zeros(n), base_position=1e-4 * r,
                  tip_deflection=1e-3 * r, sample_rate=fs, input_limit=10.0,
                  quantum={"base_position": 5e-7, "tip_position": 5e-7},
                  ranges={"base_position": (-0.1, 0.5), "tip_deflection": (-0.02, 0.02)},
                  period_samples=P, beam_start=0, analysis_start=P, signal="multisine",
                  band=(2.0, 100.0), stabiliser="test")


def test_log_round_trip(tmp_path):
    log = _small_log()
    write_log(log, tmp_path / "l.csv")
    back = read_log(tmp_path / "l.csv")
    for c in ("t", "u", "r", "p_ref", "base_position", "tip_deflection"):
        assert np.array_equal(back.column(c), log.column(c))
    assert back.ranges == log.ranges and back.band == log.band


def _mutate(log, **arrays):
    from dataclasses import replace

    return replace(log, **arrays)


def _bad_logs():
    log = _small_log()
    t = log.t.copy()
    t_back = t.copy()
    t_back[1200] = t_back[1198]
    t_jit = t.copy()
    t_jit[2500:] += 0.0004
    u = log.u.copy()
    u[3000] = 10.0
    w = log.tip_deflection.copy()
    w[3100] = 0.02
    nan = log.base_position.copy()
    nan[777] = np.nan
    return {
        "nan": (_mutate(log, base_position=nan), "column 'base_position', sample 777: nan"),
        "backwards": (_mutate(log, t=t_back), "column 't', sample 1200: .*time must increase"),
        "irregular": (_mutate(log, t=t_jit), "column 't', sample 2500: .*irregular"),
        "short": (_mutate(log, **{c: log.column(c)[:2500] for c in
                                  ("t", "u", "r", "p_ref", "base_position",
                                   "tip_deflection")}), "1 averaged period.*too short"),
        "saturated": (_mutate(log, u=u), "column 'u', sample 3000: .*saturated input"),
        "clipped": (_mutate(log, tip_deflection=w), "column 'tip_deflection', sample 3100: "
                                                    ".*clipped sensor"),
        "band": (_mutate(log, band=(1.0, 100.0)), "too short for the band"),
    }


@pytest.mark.parametrize("case", list(_bad_logs()))
def test_bad_log_named(tmp_path, case, capsys):
    log, pattern = _bad_logs()[case]
    write_log(log, tmp_path / "bad.csv")
    with pytest.raises(LogError, match=pattern):
        read_log(tmp_path / "bad.csv")
    assert main(["identify", str(tmp_path / "bad.csv")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "Traceback" not in err


def test_missing_units_and_columns(tmp_path):
    write_log(_small_log(), tmp_path / "l.csv")
    lines = (tmp_path / "l.csv").read_text().splitlines()
    k = lines.index("t,u,r,p_ref,base_position,tip_deflection")
    no_unit = lines.copy()
    no_unit[k + 1] = "s,V,V,m,,m"
    (tmp_path / "a.csv").write_text("\n".join(no_unit) + "\n")
    with pytest.raises(LogError, match="unit for every column; missing for 'base_position'"):
        read_log(tmp_path / "a.csv")
    wrong = lines.copy()
    wrong[k + 1] = "s,V,V,m,mm,m"
    (tmp_path / "b.csv").write_text("\n".join(wrong) + "\n")
    with pytest.raises(LogError, match="column 'base_position' has unit 'mm': must be 'm'"):
        read_log(tmp_path / "b.csv")
    text = lines.copy()
    cells = text[k + 5].split(",")
    cells[2] = "abc"
    text[k + 5] = ",".join(cells)
    (tmp_path / "c.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(LogError, match="column 'r', sample 3: 'abc' is not a number"):
        read_log(tmp_path / "c.csv")
    no_q = [ln for ln in lines if not ln.startswith("# quantum.tip_position")]
    (tmp_path / "d.csv").write_text("\n".join(no_q) + "\n")
    with pytest.raises(LogError, match="header key 'quantum.tip_position' is missing"):
        read_log(tmp_path / "d.csv")


# ------------------------------------------------------------------------------------ CLI
def test_cli_excite_simulate_identify(tmp_path, capsys):
    """One command each, from shaking to a config that `flexbeam design` reads."""
    prior = tmp_path / "prior.toml"
    raw = (CONFIGS / "hiwin-switching.toml").read_text().replace("damping_ratios = [0.005]",
                                                      "damping_ratios = [0.01]")
    prior.write_text(raw)
    exc, log, out = tmp_path / "e.csv", tmp_path / "log.csv", tmp_path / "id.toml"
    assert main(["excite", str(prior), "--signal", "prbs", "--periods", "6",
                 "--out", str(exc)]) == 0
    assert main(["simulate", str(CONFIGS / "identify-truth.toml"), "--excitation", str(exc),
                 "--log", str(log), "--seed", "3"]) == 0
    capsys.readouterr()
    assert main(["identify", str(log), "--config", str(prior), "--out", str(out),
                 "--report", str(tmp_path / "rep"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("omega", "zeta", "k_over_mass", "b_over_mass"):
        assert key in res
    v, (lo, hi) = res["k_over_mass"]
    assert lo <= v <= hi
    assert len(res["omega"]) == 3 and all(lo <= v <= hi for v, (lo, hi) in res["omega"])
    assert res["path"] == str(out)
    cfg = load_config(out)
    assert len(cfg.beam.measured_frequencies) == 3
    assert len(cfg.beam.frequency_uncertainty) == 3
    assert math.isclose(cfg.beam.measured_frequencies[0], res["omega"][0][0])
    from flexbeam.campaign.spec import load_spec

    spec = load_spec(res["campaign_path"])
    assert spec.truth_modes == 3 and 0 < spec.frequency_mismatch < 0.01
    for f in ("index.md", "bode.png", "residuals.png", "inputs.png"):
        assert (tmp_path / "rep" / f).stat().st_size > 0


def test_cli_usage_errors(tmp_path, capsys):
    assert main(["excite", str(CONFIGS / "hiwin-switching.toml"), "--signal", "chirp", "--band", "x",
                 "--out", str(tmp_path / "e.csv")]) == 2
    assert "--band = 'x'" in capsys.readouterr().err
    assert main(["excite", str(CONFIGS / "hiwin-switching.toml"), "--signal", "chirp", "--amplitude",
                 "4", "--out", str(tmp_path / "e.csv")]) == 2
    assert "largest amplitude" in capsys.readouterr().err
    assert not (tmp_path / "e.csv").exists()
    write_log(_small_log(), tmp_path / "l.csv")
    assert main(["identify", str(tmp_path / "l.csv"), "--out", str(tmp_path / "x.toml")]) == 2
    assert "--out needs --config" in capsys.readouterr().err
    assert main(["simulate", str(CONFIGS / "hiwin-switching.toml"), "--excitation",
                 str(tmp_path / "l.csv")]) == 2
    assert "--log" in capsys.readouterr().err


# ------------------------------------------------------------------------------ slow tier
def test_simultaneous_level_holds_for_correlated_estimates():
    """Šidák's level: for three independent normal estimates the family holds exactly at
    0.95; with correlations (an independent computation: scipy's multivariate normal
    cdf) it holds at least at 0.95. Bad counts are refused by name."""
    from scipy.stats import multivariate_normal, norm

    from flexbeam.identify.stage import simultaneous_level

    g = simultaneous_level(3)
    z = norm.ppf(0.5 + g / 2)
    assert math.isclose((2 * norm.cdf(z) - 1) ** 3, 0.95, rel_tol=1e-12)
    rng = np.random.default_rng(7)
    for _ in range(4):                       # seeded correlation matrices
        A = rng.normal(size=(3, 3))
        C = A @ A.T
        C /= np.sqrt(np.outer(np.diag(C), np.diag(C)))
        p = multivariate_normal(np.zeros(3), C).cdf(np.full(3, z), lower_limit=np.full(3, -z))
        assert p >= 0.95 - 1e-4, (C, p)
    assert simultaneous_level(1) == 0.95
    with pytest.raises(ValueError, match="count = 0: must be an integer >= 1"):
        simultaneous_level(0)


def test_modal_intervals_are_simultaneous(runs):
    """Each modal interval is +-z sigma of the fit's covariance with z at Šidák's level of
    the N modes (2.388 for N = 3), and the JSON names the levels."""
    from scipy.stats import norm

    ident = runs["chirp"][2]
    sd = np.sqrt(np.diag(ident.modal.covariance))
    z = norm.ppf(0.5 + 0.95 ** (1 / 3) / 2)
    assert math.isclose(z, 2.388, abs_tol=1e-3)
    for i in range(3):
        for est, j in ((ident.omega[i], i), (ident.zeta[i], 3 + i)):
            assert math.isclose(est.high - est.value, z * sd[j], rel_tol=1e-9)
    lv = ident.as_json()["interval_level"]
    assert math.isclose(lv["modal"], 0.95 ** (1 / 3)) and math.isclose(lv["stage"],
                                                                      0.95 ** (1 / 3))


# ------------------------------------------------------------------------------ slow tier
@pytest.mark.slow
@pytest.mark.parametrize("signal", SIGNALS)
def test_interval_coverage(prior, truth, signal):
    """Each true value inside its interval in seeded repetitions, at a rate consistent with
    the issue's >= 90 %: at least the 1 % binomial quantile of n draws at 0.9 (6 of 10), so
    that a coverage of 90 % fails this test with probability <= 1 %; and each family (the
    three omega, the three zeta, the stage's ratios) inside together at a rate consistent
    with its declared 95 % (the 1 % binomial quantile at 0.95, 7 of 10). The issue's 50
    repetitions are measured by bench/identify_coverage.py (docs/paper-notes.md N34);
    here 10 x FLEXBEAM_SLOW_SCALE, at least 10."""
    from scipy.stats import binom

    reps = max(10, int(round(10 * slow_scale())))
    exc = excitation(prior, signal)
    tv = _true_values(truth)
    hits = {}
    joint = {"omega": 0, "zeta": 0, "stage": 0}
    for seed in range(reps):
        ident = identify(run_excitation(truth, exc, seed=1000 + seed), 3, prior)
        inside = {}
        for i in range(3):
            inside[f"omega_{i + 1}"] = ident.omega[i].contains(tv["omega"][i])
            inside[f"zeta_{i + 1}"] = ident.zeta[i].contains(tv["zeta"][i])
        for k in ("k_over_mass", "b_over_mass", "coulomb_over_mass"):
            inside[k] = getattr(ident, k).contains(tv[k])
        for k, v in inside.items():
            hits[k] = hits.get(k, 0) + v
        for fam in joint:
            joint[fam] += all(v for k, v in inside.items()
                              if k.startswith(fam) or (fam == "stage" and "mass" in k))
    k_min = binom.ppf(0.01, reps, 0.9)
    assert all(h >= k_min for h in hits.values()), (k_min, reps, hits)
    j_min = binom.ppf(0.01, reps, 0.95)
    assert all(h >= j_min for h in joint.values()), (j_min, reps, joint)


def test_round_trip_identify_design_simulate(runs, truth):
    """identify -> config -> design -> simulate on the truth that made the log: Lemma 1's
    certificate holds and the demo move (the paper's square wave, 30 s) has no sample
    outside X, with V inside Omega. (The sampled-loop check fails for this config as it does
    for the shipped hiwin-switching.toml, whose inner settings it keeps: docs/paper-notes.md N29.)"""
    from flexbeam.analysis.metrics import run_metrics
    from flexbeam.identify.export import identified_config
    from flexbeam.inner.report import design_report
    from flexbeam.simulation import parse_disturbance, parse_target
    from flexbeam.simulation.run import simulate

    raw = tomllib.loads((CONFIGS / "hiwin-switching.toml").read_text())
    cfg = parse_config(identified_config(raw, runs["prbs"][2], "hiwin-switching.toml"), "identified")
    assert design_report(cfg).certified
    r = simulate(truth, "c1", duration=30.0, target=parse_target("square:0,0.4@15"),
                 disturbance=parse_disturbance("none", truth.disturbance_bound),
                 controller_cfg=cfg)
    m = run_metrics(r, truth)
    assert all(v == 0 for v in m["violations"].values()), m["violations"]
    assert m["peak_V_over_c2"] < 1.0


def test_held_base_sticks_and_biases_mode_1(prior, truth):
    """The finding behind the carrier (docs/paper-notes.md N34): with the base held by the
    PD, the Coulomb friction makes it stick and slip at random, and zeta_1 comes out biased
    (0 % coverage in 50 repetitions of the chirp); with the carrier the error is ten times
    smaller and under 1 %."""
    tz = beam_modes(truth.beam, truth.stage, 1).damping[0]
    held = identify(run_excitation(truth, excitation(prior, "chirp", carrier=False), seed=11),
                    3, prior)
    slid = identify(run_excitation(truth, excitation(prior, "chirp"), seed=11), 3, prior)
    assert not held.zeta[0].contains(tz) and abs(held.zeta[0].value / tz - 1) > 0.03
    e_held, e_slid = (abs(x.zeta[0].value / tz - 1) for x in (held, slid))
    assert e_slid < 0.01 and e_held > 10 * e_slid, (e_held, e_slid)


def test_log_without_stage_part(runs):
    """A log of the beam part alone: the modes are found, the stage fit refuses by name."""
    from dataclasses import replace

    _, log, _ = runs["prbs"]
    b = log.beam_start
    cut = replace(log, **{c: log.column(c)[b:] for c in ("t", "u", "r", "p_ref",
                                                          "base_position",
                                                          "tip_deflection")},
                  beam_start=0, analysis_start=log.analysis_start - b)
    with pytest.raises(ValueError, match="column 'base_position'.*no stage part"):
        identify(cut, 3)


def test_log_mat_round_trip(tmp_path):
    """The .mat form holds the same log and is checked the same way."""
    log = _small_log()
    write_log(log, tmp_path / "l.mat")
    back = read_log(tmp_path / "l.mat")
    for c in ("t", "u", "r", "p_ref", "base_position", "tip_deflection"):
        assert np.array_equal(back.column(c), log.column(c))
    assert back.quantum == log.quantum and back.period_samples == log.period_samples
    bad, pattern = _bad_logs()["saturated"]
    write_log(bad, tmp_path / "bad.mat")
    with pytest.raises(LogError, match=pattern):
        read_log(tmp_path / "bad.mat")


def test_more_modes_than_the_data_show(runs, prior):
    """Five modes asked of a 3-mode truth: refused by name, with or without a prior."""
    _, log, _ = runs["multisine"]
    with pytest.raises(ValueError, match="--modes = 5: the fit is not identifiable"):
        identify(log, 5)
    with pytest.raises(ValueError, match="--modes = 5: no resonance peak .* within 30 %"):
        identify(log, 5, prior)
