"""What the comparison report shows: settling relative to the error floor, figure 5's zooms,
the equal-safety table."""

import numpy as np
import pytest

from flexbeam.analysis.metrics import FLOOR_FACTOR, SETTLING_BAND, floor_settling, run_metrics
from flexbeam.simulation import parse_disturbance, parse_target
from flexbeam.simulation.closed_loop import SimulationResult


def _plain_settling(t, e):
    out = np.flatnonzero(np.abs(e) >= SETTLING_BAND)
    if len(out) and out[-1] + 1 == len(e):
        return None
    return 0.0 if len(out) == 0 else float(t[out[-1] + 1] - t[0])


def test_floor_settling_of_a_decay_on_a_floor_closed_form():
    """e = A exp(-t/tau) + f cos(W t): the floor is f, the band 2 f, and the error last leaves
    it about tau ln(A / f) (where the decay equals f at a crest), within one period."""
    t = np.arange(0, 15.0, 2e-4)
    A, tau, f, W = 0.4, 0.3, 3e-4, 2 * np.pi * 50
    r = floor_settling(t, A * np.exp(-t / tau) + f * np.cos(W * t))
    assert r["error_floor"] == pytest.approx(f, rel=1e-3)
    assert r["floor_band"] == pytest.approx(FLOOR_FACTOR * f, rel=1e-3)
    expected = tau * np.log(A / f)
    assert expected - 2 * np.pi / W <= r["settling_time_floor"] <= expected + 1e-3
    assert _plain_settling(t, A * np.exp(-t / tau) + f * np.cos(W * t)) is None  # the plain one


def test_floor_settling_is_the_plain_one_below_the_band():
    t = np.arange(0, 5.0, 2e-4)
    e = 0.4 * np.exp(-t / 0.1) * np.cos(72.5 * t) + 1e-6 * np.sin(3000 * t)
    r = floor_settling(t, e)
    assert r["floor_band"] == SETTLING_BAND
    assert r["settling_time_floor"] == pytest.approx(_plain_settling(t, e), abs=2e-4)


def test_a_ringing_that_has_not_died_out_is_never_settled():
    """Mode 1's ringing (0.5 % at 72.5 rad/s) halves in 1.9 s < the 3 s window of a 15 s move:
    the two windows differ by more than the factor 2, no floor. A slow drift (tau = 30 s) passes."""
    t = np.arange(0, 15.0, 2e-4)
    assert floor_settling(t, 0.01 * np.exp(-0.005 * 72.5 * t) * np.cos(72.5 * t)
                          )["settling_time_floor"] is None
    slow = floor_settling(t, 0.01 * np.exp(-t / 30) * np.cos(72.5 * t))
    assert slow["settling_time_floor"] is not None
    with pytest.raises(ValueError, match="window = 0.7"):
        floor_settling(t, t, window=0.7)


def test_c1_under_a_random_disturbance_settles_to_its_floor(hiwin):
    """The plain 0.1 mm band says C1 settles late or never under the full random disturbance;
    relative to the floor it settles within a second, as without disturbance."""
    from flexbeam.simulation.run import simulate

    r = simulate(hiwin, "c1", duration=5.0, target=parse_target("step:0.4"),
                 disturbance=parse_disturbance("random:2.2", hiwin.disturbance_bound))
    m = run_metrics(r, hiwin)
    assert m["settling_time"] is None or m["settling_time"] > 2.0
    assert 0.3 < m["settling_time_floor"] < 1.0
    assert m["error_floor"] > SETTLING_BAND / FLOOR_FACTOR
    e = r.log["tip_position"] - r.log["target"]
    k = np.searchsorted(r.t, m["settling_time_floor"])
    assert np.max(np.abs(e[k:])) <= FLOOR_FACTOR * m["error_floor"]


def _fake(t, target, p):
    n = len(t)
    log = {k: np.zeros(n) for k in ("u", "tip_deflection")}
    log.update(target=target, tip_position=p)
    return SimulationResult(t=t, log=log, x_ref=np.zeros((0, 4)))


def test_figure_5_zooms_on_the_first_seconds_of_each_move():
    from flexbeam.analysis.figures import MAX_ZOOM_PANELS, tip_positions_figure

    t = np.arange(0, 30.0, 1e-3)
    target = np.where((t % 10) < 5, 0.4, 0.0)                 # six moves
    results = {"c1": _fake(t, target, target), "zv": _fake(t, target, 0.99 * target)}
    fig = tip_positions_figure(results, transient=1.5)
    assert len(fig.zoom_axes) == MAX_ZOOM_PANELS == 4
    for j, (top, bottom) in enumerate(fig.zoom_axes):
        for ax in (top, bottom):
            x = np.concatenate([ln.get_xdata() for ln in ax.get_lines() if len(ln.get_xdata()) > 2])
            assert x.min() >= 0.0 and x.max() <= 1.5
        assert f"from t = {5 * j:g} s" in top.get_title()
        assert bottom.get_ylim() == pytest.approx((-0.01, 0.01))
    assert "first 4 of 6 moves" in fig.axes[0].get_title()
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    assert lines["C1"].get_xdata()[-1] == pytest.approx(30.0 - 1e-3)     # the whole run on top


def test_equal_safety_rows_name_the_tuned_limits():
    from flexbeam.analysis.report import EQUAL_SAFETY_HEAD, equal_safety_rows, equal_safety_text
    from flexbeam.baselines.fastest import FastestTuning

    ft = FastestTuning(name="zvd", scale=0.8, feasible=True, upper_scale=1.025,
                       infeasible_scale=0.81, limits={"vmax": 1.6, "amax": 8.96}, move_time=0.5,
                       settling_time=0.48, peaks={}, limited_by="tip_deflection_rate",
                       moves=[(0.0, 0.4)], evaluations=9, wall_time_s=1.0)
    m = {"settling_time": 0.5, "settling_time_floor": 0.5, "violations": {"a": 0, "b": 2}}
    rows = equal_safety_rows({"zvd": ft}, {"c1": m, "zvd": m, "zvd_fastest": m},
                             {"zvd_fastest": "ZVD fastest"})
    assert all(len(r) == len(EQUAL_SAFETY_HEAD) for r in rows)
    assert rows[2] == ["ZVD fastest", "0.8", "1.6", "8.96", "-", "0.5", "0.48", "0.5", "0.5",
                       "2", "tip_deflection_rate"]
    assert equal_safety_text({}, {}, {}) == ""


def test_the_envelope_keeps_every_bins_extremes_and_draws_the_same_pixels():
    """A 30 s trace at 5 kHz thinned by :func:`envelope` keeps its first and last samples and
    each bin's minimum and maximum (so every stretch of whole bins has the same extremes), and
    drawn at the figure's resolution it colours the same pixels as the whole trace, but for
    the antialiased edges."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexbeam.analysis.figures import DPI, envelope

    rng = np.random.default_rng(3)
    t = np.arange(150_000) / 5000.0
    y = np.sin(2 * np.pi * 0.2 * t) + 0.05 * rng.standard_normal(len(t)) \
        + np.where((t > 12.0) & (t < 12.001), 0.8, 0.0)               # a spike of 5 samples
    cols = 1760
    te, ye = envelope(t, y, cols)
    assert te[0] == t[0] and te[-1] == t[-1] and np.all(np.diff(te) >= 0)
    assert len(te) <= 2 * cols + 2 and ye.max() == y.max() and ye.min() == y.min()
    k = -(-len(y) // cols)
    for a in (0, 37 * k, 900 * k):                 # stretches of whole bins
        b = a + 25 * k
        inside = (te >= t[a]) & (te <= t[b - 1])
        assert ye[inside].max() == y[a:b].max() and ye[inside].min() == y[a:b].min()
    short = np.arange(10.0)
    assert envelope(short, short, 8)[0] is short   # short traces are kept whole

    def pixels(tt, yy):
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(tt, yy, lw=1, color="k")
        ax.set_xlim(0, 30)
        ax.set_ylim(-1.3, 1.9)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., 0].astype(float) / 255.0
        plt.close(fig)
        return img

    fig_dpi = plt.rcParams["figure.dpi"]
    plt.rcParams["figure.dpi"] = DPI
    try:
        full, thin = pixels(t, y), pixels(te, ye)
    finally:
        plt.rcParams["figure.dpi"] = fig_dpi
    ink_full, ink_thin = full < 0.5, thin < 0.5
    assert ink_full.sum() > 10_000
    assert np.sum(ink_full != ink_thin) < 0.03 * ink_full.sum()
    assert np.sum(np.abs(full - thin) > 0.5) < 0.03 * ink_full.sum()


def test_the_png_compression_level_leaves_every_pixel_as_it_was(tmp_path, monkeypatch):
    """The PNGs are written at zlib level :data:`PNG_COMPRESS_LEVEL` (1, for speed): decoded,
    a figure's pixels equal those of the same figure written at Pillow's default level 6,
    and the level is really applied (the files differ)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from flexbeam.analysis import figures as F

    assert F.PNG_COMPRESS_LEVEL == 1
    rng = np.random.default_rng(5)
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    t = np.linspace(0.0, 30.0, 4000)
    ax.plot(t, np.sin(t) + 0.05 * rng.standard_normal(t.size), label="noisy")
    ax.legend()
    F._write_figure(fig, tmp_path / "fast.png", F.DPI)
    monkeypatch.setattr(F, "PNG_COMPRESS_LEVEL", 6)
    F._write_figure(fig, tmp_path / "default.png", F.DPI)
    plt.close(fig)
    a = np.asarray(Image.open(tmp_path / "fast.png"))
    b = np.asarray(Image.open(tmp_path / "default.png"))
    assert a.shape == b.shape and np.array_equal(a, b)
    assert (tmp_path / "fast.png").read_bytes() != (tmp_path / "default.png").read_bytes()


def _short_results(cfg):
    from flexbeam.simulation.run import simulate

    dist = parse_disturbance("none", cfg.disturbance_bound)
    target = parse_target("square:0,0.4@0.5")
    return {n: simulate(cfg, n, duration=1.2, target=target, disturbance=dist)
            for n in ("c1", "c3", "zv")}


def test_the_figures_drawn_in_forked_processes_are_the_ones_drawn_here(hiwin, tmp_path,
                                                                       monkeypatch):
    """:func:`comparison_figures` with 2 workers writes the same PNG bytes as with 1 (drawn in
    this process), and every SVG; a figure that fails in a worker raises here."""
    import os

    from flexbeam.analysis import figures as F

    monkeypatch.setattr(F, "_idle_cores", lambda: 2)      # fork whatever the machine's load
    forks = []
    real_fork = os.fork
    monkeypatch.setattr(os, "fork", lambda: forks.append(1) or real_fork())

    results = _short_results(hiwin)
    one = F.comparison_figures(results, hiwin, tmp_path / "one", workers=1)
    two = F.comparison_figures(results, hiwin, tmp_path / "two", workers=2)
    assert [p.name for p in one] == [p.name for p in two] and len(one) == 8
    assert len(forks) == 2                                  # the pool's two workers
    for a, b in zip(one, two):
        assert b.stat().st_size > 1000
        if a.suffix == ".png":
            assert a.read_bytes() == b.read_bytes(), a.name
    broken = dict(results)
    broken["c3"] = SimulationResult(t=results["c3"].t, log={}, x_ref=results["c3"].x_ref,
                                    wall_time_s=0.0, design=None)
    with pytest.raises(KeyError):
        F.comparison_figures(broken, hiwin, tmp_path / "broken", workers=2)


def test_the_figures_fork_only_onto_idle_cores(monkeypatch):
    from flexbeam.analysis import figures as F

    monkeypatch.setattr(F.os, "cpu_count", lambda: 2)
    for load, idle in ((0.0, 3), (1.0, 2), (1.4, 1), (2.0, 1), (3.1, 1), (9.0, 1)):
        monkeypatch.setattr(F.os, "getloadavg", lambda load=load: (load, 0.0, 0.0))
        assert F._idle_cores() == idle, load
    ran = []
    monkeypatch.setattr(F, "_idle_cores", lambda: 1)
    F._run_jobs([lambda: ran.append(os_pid()) for _ in range(3)], 2)
    assert ran == [os_pid()] * 3                             # in this process, in order
    import multiprocessing as mp
    from types import SimpleNamespace

    ran.clear()
    monkeypatch.setattr(F, "_idle_cores", lambda: 2)
    monkeypatch.setattr(mp, "current_process", lambda: SimpleNamespace(daemon=True))
    F._run_jobs([lambda: ran.append(os_pid()) for _ in range(3)], 2)
    assert ran == [os_pid()] * 3                             # a daemon (pool worker) may not fork


def os_pid():
    import os

    return os.getpid()


def test_the_figure_process_writes_the_files_drawn_here(hiwin, tmp_path, monkeypatch):
    """:class:`FigureProcess` (forked before the runs, sent them after) writes the PNG and SVG
    bytes :func:`comparison_figures` writes in this process (the SVGs with a fixed hash salt
    and date); its exception is raised here, and one closed unsent exits without drawing."""
    import matplotlib

    from flexbeam.analysis import figures as F

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    monkeypatch.setitem(matplotlib.rcParams, "svg.hashsalt", "flexbeam-test")
    monkeypatch.setattr(F, "_idle_cores", lambda: 1)
    assert F.figure_process(hiwin, tmp_path / "loaded") is None     # no idle core: drawn here
    monkeypatch.setattr(F, "_idle_cores", lambda: 2)
    results = _short_results(hiwin)
    here = F.comparison_figures(results, hiwin, tmp_path / "here", workers=1)
    with F.figure_process(hiwin, tmp_path / "forked", workers=1) as fp:
        assert isinstance(fp, F.FigureProcess)
        there = fp.draw(results)
    assert fp._proc.exitcode == 0
    assert [p.name for p in there] == [p.name for p in here] and len(here) == 8
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes(), a.name
    broken = dict(results)
    broken["c3"] = SimulationResult(t=results["c3"].t, log={}, x_ref=results["c3"].x_ref)
    with F.FigureProcess(hiwin, tmp_path / "broken", workers=1) as fp:
        with pytest.raises(KeyError):
            fp.draw(broken)
    import os

    monkeypatch.setattr(F, "comparison_figures", lambda *a, **k: os._exit(3))   # dies drawing
    with F.FigureProcess(hiwin, tmp_path / "dead", workers=1) as fp:
        with pytest.raises(RuntimeError, match="exited with code 3 before it wrote"):
            fp.draw(results)
    unsent = F.FigureProcess(hiwin, tmp_path / "unsent")
    unsent.close()
    assert unsent._proc.exitcode == 0 and not (tmp_path / "unsent").exists()
    with pytest.raises(RuntimeError, match="no runs were sent"):
        unsent.wait()


def test_the_runs_sent_to_the_figure_process_keep_every_bit():
    """The columns handed to the figure process: an array with the bits of another is sent
    once (the common time axis), one that differs only by a signed zero or a NaN's payload
    is not; what arrives has the same bits, strided columns included."""
    import multiprocessing as mp
    import os

    from flexbeam.analysis import figures as F

    t = np.arange(2000) / 5000.0
    log2d = np.random.default_rng(1).standard_normal((2000, 4))
    target = np.where(t < 0.2, 0.0, 0.4)
    minus = target.copy()
    minus[:5] = -0.0
    nan = np.full(2000, np.nan)
    other_nan = nan.copy()
    other_nan.view(np.uint64)[7] |= 1
    log = lambda tg, u: {"tip_position": log2d[:, 0], "target": tg, "u": u,
                         "tip_deflection": log2d[:, 2]}
    results = {"c1": _fake(t, target, target), "zv": _fake(t.copy(), minus, target),
               "zvd": _fake(t.copy(), target.copy(), target)}
    for (name, u) in (("c1", nan), ("zv", nan.copy()), ("zvd", other_nan)):
        results[name].log.update(log(results[name].log["target"], u))
    results["c1"].log.update(tip_deflection_rate=log2d[:, 1], base_position=log2d[:, 3],
                             base_velocity=log2d[::-1, 1])
    runs, arrays = F._figure_runs(results)
    assert runs["c1"][0] == runs["zv"][0] == runs["zvd"][0]              # t once
    assert runs["c1"][1]["target"] == runs["zvd"][1]["target"] != runs["zv"][1]["target"]
    assert runs["c1"][1]["u"] == runs["zv"][1]["u"] != runs["zvd"][1]["u"]
    a, b = mp.get_context("fork").Pipe()
    pid = os.fork()
    if pid == 0:                                         # echo the received bits back
        got = F._receive_runs(b)
        b.send({n: (r.t.tobytes(), {k: v.tobytes() for k, v in r.log.items()})
                for n, r in got.items()})
        os._exit(0)
    F._send_runs(a, pid, results)
    echoed = a.recv()
    os.waitpid(pid, 0)
    for name, r in results.items():
        assert echoed[name][0] == r.t.tobytes()
        assert set(echoed[name][1]) == set(F._FIGURE_C1_LOG if name == "c1" else F._FIGURE_LOG)
        for k, v in echoed[name][1].items():
            assert v == np.ascontiguousarray(r.log[k]).tobytes(), (name, k)
