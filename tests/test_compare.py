"""All controllers on the shipped configuration: finite runs, C1 inside X, the paper's picture."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIGS, slow_scale
from flexbeam.analysis.metrics import run_metrics
from flexbeam.inner.design import design_inner
from flexbeam.simulation import parse_disturbance, parse_target
from flexbeam.simulation.run import CONTROLLER_NAMES, simulate

KEYS = {"settling_time", "peak_tip_deflection", "peak_tip_deflection_rate", "peak_base_velocity",
        "violations", "max_abs_input", "saturated_samples", "steady_state_error"}


@pytest.fixture(scope="module")
def runs(hiwin):
    design = design_inner(hiwin)
    out = {}
    for name in CONTROLLER_NAMES:
        r = simulate(hiwin, name, duration=3.0, target=parse_target("square:0,0.4@15"),
                     disturbance=parse_disturbance("none", hiwin.disturbance_bound),
                     design=design)
        out[name] = (r, run_metrics(r, hiwin))
    return out


def test_every_run_is_finite_and_has_the_metric_keys(runs):
    for name, (r, m) in runs.items():
        for k, v in r.log.items():
            assert np.all(np.isfinite(v)), (name, k)
        assert KEYS <= set(m)
        assert set(m["violations"]) == {"tip_deflection", "tip_deflection_rate",
                                        "base_position", "base_velocity"}


def test_c1_stays_inside_x_and_settles(runs):
    r, m = runs["c1"]
    assert sum(m["violations"].values()) == 0
    assert m["saturated_samples"] == 0
    # the paper: about 0.44 s without Coulomb friction; with the shipped 5 N the stage sticks
    # short of the 0.1 mm band and the integrator frees it (0.46 s without friction, N22)
    assert 0.40 < m["settling_time"] < 1.0


def test_the_paper_picture(runs):
    """C3 rings far outside the deflection bound, ZV/ZVD hold |w| but exceed the rate bound,
    C1 keeps both (section VIII.C and the issue's reference sketch)."""
    c3, zv, zvd, c1 = (runs[k][1] for k in ("c3", "zv", "zvd", "c1"))
    assert c3["peak_tip_deflection"] > 0.010 and c3["settling_time"] is None
    for m in (zv, zvd):
        assert m["peak_tip_deflection"] < 0.005 and m["peak_tip_deflection_rate"] > 0.08
    assert c1["peak_tip_deflection"] < 0.005 and c1["peak_tip_deflection_rate"] < 0.08


def test_cli_simulate_json_and_files(tmp_path):
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "simulate", str(CONFIGS / "hiwin-switching.toml"),
                        "--controller", "c3", "--duration", "1", "--out", str(tmp_path), "--json",
                        "--mat"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert KEYS <= set(d)
    assert (tmp_path / "c3_timeseries.csv").stat().st_size > 1000
    assert (tmp_path / "c3_timeseries.mat").exists() and (tmp_path / "c3_metrics.json").exists()
    bad = subprocess.run([sys.executable, "-m", "flexbeam.cli", "simulate",
                          str(CONFIGS / "hiwin-switching.toml"), "--controller", "c9"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--controller = 'c9'" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "flexbeam.cli", "simulate",
                          str(CONFIGS / "hiwin-switching.toml"), "--controller", "c1", "--disturbance",
                          "wobble"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--disturbance = 'wobble'" in bad.stderr


@pytest.mark.slow
def test_cli_compare_report(tmp_path):
    duration = max(3.0, 30.0 * slow_scale())
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "compare", str(CONFIGS / "hiwin-switching.toml"),
                        "--out", str(tmp_path), "--duration", str(duration), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    from flexbeam.baselines.fastest import TUNABLE

    assert set(d) == set(CONTROLLER_NAMES) | {f"{n}_fastest" for n in TUNABLE}
    assert all(KEYS <= set(v) for v in d.values())
    for stem in ("fig5_tip_positions", "fig6_inputs", "fig7_deflections", "fig10_c1_constraints"):
        assert (tmp_path / f"{stem}.png").stat().st_size > 10_000
        assert (tmp_path / f"{stem}.svg").exists()
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 4 and "C1 two-loop" in page
    assert "Move time at equal safety" in page
    assert (tmp_path / "metrics.csv").read_text().count("\n") == 1 + len(d)


def test_profiles_respect_their_limits_and_end_at_rest():
    from flexbeam.baselines.profiles import chopped_ramp, jerk_limited, trapezoid

    for f, vmax, amax in ((trapezoid(0.0, 0.4, 1.0, 2.0, 14.0), 2.0, 14.0),
                          (jerk_limited(0.4, 0.0, 0.5, 2.0, 14.0, 500.0), 2.0, 14.0),
                          (chopped_ramp(0.0, 0.4, 0.0, 0.5), 0.5, 0.0)):
        t = np.linspace(-1, 3, 4001)
        pva = np.array([f(x) for x in t])
        assert np.all(np.abs(pva[:, 1]) <= vmax + 1e-9) and np.all(np.abs(pva[:, 2]) <= amax + 1e-9)
        assert pva[-1, 1] == 0.0 and pva[0, 1] == 0.0
        # position is the integral of velocity
        assert abs(np.trapezoid(pva[:, 1], t) - (pva[-1, 0] - pva[0, 0])) < 2e-3
    f = trapezoid(0.0, 0.4, 0.0, 2.0, 14.0)
    assert f.duration == pytest.approx(2 * 2.0 / 14.0 + (0.4 - 14.0 * (2 / 14) ** 2) / 2.0)


def test_cli_compare_with_the_figure_process_writes_the_same_files(tmp_path, monkeypatch, capsys):
    """``flexbeam compare`` with a core idle (the figures drawn by the process forked before
    the runs, its own pool of 2) writes the bytes it writes drawing them in this process
    (PNGs, SVGs with a fixed hash salt and date, metrics) and prints the same; when the runs
    fail, the figure process is reaped and the error is the runs'."""
    import multiprocessing as mp

    import matplotlib

    import flexbeam.analysis.compare as C
    from flexbeam.analysis import figures as F
    from flexbeam.cli import main

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    monkeypatch.setitem(matplotlib.rcParams, "svg.hashsalt", "flexbeam-test")
    started = []
    real_init = F.FigureProcess.__init__
    monkeypatch.setattr(F.FigureProcess, "__init__",
                        lambda self, *a, **k: started.append(1) or real_init(self, *a, **k))
    printed = {}
    for idle in (1, 2):
        monkeypatch.setattr(F, "_idle_cores", lambda idle=idle: idle)
        out = tmp_path / f"idle{idle}"
        assert main(["compare", str(CONFIGS / "hiwin-switching.toml"), "--out", str(out),
                     "--duration", "3"]) == 0
        printed[idle] = capsys.readouterr().out.replace(str(out), "OUT")
        assert len(started) == idle - 1
    assert printed[1] == printed[2]
    names = sorted(p.name for p in (tmp_path / "idle1").iterdir()
                   if p.suffix in (".png", ".svg") or p.name.startswith("metrics."))
    assert len(names) == 10
    for n in names:
        assert (tmp_path / "idle1" / n).read_bytes() == (tmp_path / "idle2" / n).read_bytes(), n

    def fail(*a, **k):
        raise RuntimeError("the runs failed")

    monkeypatch.setattr(C, "compare", fail)
    with pytest.raises(RuntimeError, match="the runs failed"):
        main(["compare", str(CONFIGS / "hiwin-switching.toml"), "--out", str(tmp_path / "f"),
              "--duration", "3"])
    assert len(started) == 2 and mp.active_children() == []
    assert not any(p.suffix == ".png" for p in (tmp_path / "f").iterdir())
