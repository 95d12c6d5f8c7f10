"""Issue 12: what reaches C is checked, a law file is checked completely, outputs are atomic."""

import io
import json
import os
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import CONFIGS
from flexbeam import runtime
from flexbeam.files import atomic_write
from flexbeam.outer.explicit import (ExplicitLaw, LawFileError, build_explicit_law,
                                     check_law_matches)
from flexbeam.outer.law import _digest
from flexbeam.outer.replanner import Replanner
from flexbeam.outer.setup import planner_for


@pytest.fixture(scope="module")
def law_setup(hiwin, tmp_path_factory):
    planner, _ = planner_for(hiwin, sample_period=0.02)
    law = build_explicit_law(planner, samples=40, trajectory_moves=4, seed=3, progress=False)
    path = law.save(tmp_path_factory.mktemp("law") / "law.npz")
    return planner, law, path


@contextmanager
def deadline(seconds):
    """Fail instead of hanging (a corrupt tree once looped forever inside C)."""
    def alarm(*_):
        raise TimeoutError(f"no answer within {seconds} s")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _arrays(path):
    with np.load(path, allow_pickle=False) as d:
        meta = json.loads(bytes(d["meta"]).decode())
        return {k: d[k].copy() for k in d.files if k != "meta"}, meta


def _write(path, arrays, meta, digest=True):
    meta = dict(meta)
    if digest:
        meta["content_sha256"] = _digest(arrays)
    np.savez(path, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    return path


def _bounded_answers(law, planner, rng, count=60):
    """Evaluate the C locator of a loaded law at random states: it must answer, and never with
    |u_r| above the law's budget."""
    c = runtime.PwaLaw(law.flat())
    g = planner.grid
    for _ in range(count):
        q = rng.uniform(law.lower, law.upper)
        b = rng.uniform(g.lower[2], g.upper[2])
        q[2] += b
        u, region, status = c.evaluate(q, b)
        assert np.isfinite(u)
        assert region == -1 or abs(u) <= law.budget * (1 + 1e-6), (u, region, status)


def _inner_node(arrays):
    return int(np.flatnonzero(arrays["node_dim"] >= 0)[0])


CORRUPTIONS = {
    "child out of range": lambda a: a["node_left"].__setitem__(_inner_node(a), 10 ** 6),
    "cycle": lambda a: a["node_right"].__setitem__(_inner_node(a), 0),
    "split dimension": lambda a: a["node_dim"].__setitem__(_inner_node(a), 9),
    "row_start past the arrays": lambda a: a["row_start"].__setitem__(-1, a["b"].size + 400),
    "NaN rows": lambda a: a["A_rows"].__setitem__((0, 0), np.nan),
    "leaf item": lambda a: a["leaf_items"].__setitem__(0, 10 ** 5),
    "NaN gain": lambda a: a["gain"].__setitem__((0, 1), np.nan),
    "inverted box": lambda a: a["lower"].__setitem__(0, a["upper"][0] + 1.0),
}


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_each_known_corruption_is_refused_with_its_item(law_setup, tmp_path, name):
    """The issue's corrupt law files, each with a valid digest (so the structural check, not
    the digest, must find it), and each with the stale digest."""
    _, _, path = law_setup
    arrays, meta = _arrays(path)
    CORRUPTIONS[name](arrays)
    with deadline(20), pytest.raises(LawFileError) as exc:
        ExplicitLaw.load(_write(tmp_path / "bad.npz", arrays, meta))
    assert str(tmp_path / "bad.npz") in str(exc.value) and "digest" not in str(exc.value)
    with deadline(20), pytest.raises(LawFileError, match="digest mismatch"):
        ExplicitLaw.load(_write(tmp_path / "stale.npz", arrays, meta, digest=False))


@pytest.mark.parametrize("version", [True, 1.0, "2", None, 99])
def test_format_version_must_be_this_integer(law_setup, tmp_path, version):
    _, _, path = law_setup
    arrays, meta = _arrays(path)
    meta["format_version"] = version
    with pytest.raises(LawFileError, match="format_version"):
        ExplicitLaw.load(_write(tmp_path / "v.npz", arrays, meta))


def test_truncated_empty_and_incomplete_files(law_setup, tmp_path):
    _, _, path = law_setup
    raw = path.read_bytes()
    for name, data in (("empty", b""), ("half", raw[:len(raw) // 2]), ("text", b"hello")):
        p = tmp_path / f"{name}.npz"
        p.write_bytes(data)
        with pytest.raises(LawFileError, match="not an explicit-law file"):
            ExplicitLaw.load(p)
    arrays, meta = _arrays(path)
    del arrays["gain"]
    with pytest.raises(LawFileError, match="arrays missing: gain"):
        ExplicitLaw.load(_write(tmp_path / "nogain.npz", arrays, meta))
    with pytest.raises(LawFileError, match="not an explicit-law file"):
        ExplicitLaw.load(tmp_path)                      # a folder


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_byte_corruptions_never_crash_hang_or_leave_the_budget(law_setup, tmp_path, data):
    """Random byte corruptions of a valid file: load refuses (LawFileError) or gives a law
    whose C locator answers within the budget; never another exception, a crash or a hang."""
    planner, law, path = law_setup
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    p = tmp_path / "fuzz.npz"
    p.write_bytes(bytes(raw))
    with deadline(20):
        try:
            loaded = ExplicitLaw.load(p)
        except LawFileError:
            return
        _bounded_answers(loaded, planner, np.random.default_rng(0), 20)


def _uncompressed(path):
    """The law's members as an uncompressed zip, so byte flips reach the arrays' values."""
    arrays, meta = _arrays(path)
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    return bytearray(buf.getvalue())


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_fuzz_value_corruptions_with_a_recomputed_digest(law_setup, tmp_path, data):
    """A hostile file (digest recomputed after the edit): values of random arrays replaced by
    random integers, huge numbers, NaN or infinities. The structural checks refuse it or the
    law is still safe to evaluate."""
    planner, law, path = law_setup
    arrays, meta = _arrays(path)
    for _ in range(data.draw(st.integers(1, 4))):
        key = data.draw(st.sampled_from(sorted(arrays)))
        a = arrays[key]
        if a.size == 0:
            continue
        i = data.draw(st.integers(0, a.size - 1))
        if a.dtype.kind == "f":
            v = data.draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, 7.5]))
        else:
            v = data.draw(st.sampled_from([-2, -1, 0, 1, 3, 2 ** 31 - 1, 10 ** 6]))
        a.reshape(-1)[i] = v
    p = _write(tmp_path / "hostile.npz", arrays, meta)
    with deadline(20):
        try:
            loaded = ExplicitLaw.load(p)
        except LawFileError:
            return
        _bounded_answers(loaded, planner, np.random.default_rng(1), 20)


def test_a_law_for_another_config_is_refused(law_setup, hiwin):
    """The issue: a law built for hiwin-switching.toml used with a config of lower u_M and d."""
    planner, law, path = law_setup
    loaded = ExplicitLaw.load(path)
    Replanner(planner, 0.02, law=loaded)                    # its own design: accepted
    other = replace(hiwin, stage=replace(hiwin.stage, input_limit=7.0),
                    disturbance_bound=1.5)
    other_planner, _ = planner_for(other, sample_period=0.02)
    with pytest.raises(LawFileError, match="built for another design: budget"):
        Replanner(other_planner, 0.02, law=loaded)
    bare = ExplicitLaw.load(path)
    bare.meta = {k: v for k, v in bare.meta.items() if k != "depends_on"}
    with pytest.raises(LawFileError, match="no design fingerprint"):
        check_law_matches(bare, planner)


def test_cli_explicit_info_refuses_a_corrupt_law(law_setup, tmp_path):
    _, _, path = law_setup
    arrays, meta = _arrays(path)
    CORRUPTIONS["cycle"](arrays)
    bad = _write(tmp_path / "cycle.npz", arrays, meta)
    r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "explicit", "info", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "cycle" in r.stderr and str(bad) in r.stderr


# ------------------------------------------------------------------------- arrays to C
@pytest.fixture(scope="module")
def fast_loop(hiwin):
    from flexbeam.inner.design import design_inner
    from flexbeam.simulation.closed_loop import _truth_and_loop
    from flexbeam.simulation.disturbance import Disturbance

    _, kw = _truth_and_loop(hiwin, design_inner(hiwin), Disturbance("none"), None)
    return runtime.FastLoop(**kw)


def test_fast_loop_run_checks_every_buffer(fast_loop):
    """The issue: a float32 log overflowed the heap, an int8 log crashed, a read-only one was
    written, a 2-D disturbance was read row by row."""
    steps = 5
    u_r, delta = np.zeros(steps), np.zeros(steps)
    log, _ = fast_loop.run(u_r, delta)
    assert log.shape == (steps, 9) and np.all(np.isfinite(log))
    for bad in (np.zeros((steps, 9), np.float32), np.zeros((steps, 9), np.int8)):
        with pytest.raises(ValueError, match="log: dtype"):
            fast_loop.run(u_r, delta, log=bad)
    ro = np.zeros((steps, 9))
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        fast_loop.run(u_r, delta, log=ro)
    assert not ro.any()
    with pytest.raises(ValueError, match="delta: shape"):
        fast_loop.run(u_r, np.zeros((steps, 3)))
    with pytest.raises(ValueError, match="u_r: shape"):
        fast_loop.run(np.zeros((steps, 2)), delta)
    with pytest.raises(ValueError, match="noise: shape"):
        fast_loop.run(u_r, delta, noise=np.zeros((steps, 3)))


def test_c_array_gate():
    a = runtime.c_array([1, 2, 3], "x", (3,))
    assert a.dtype == np.float64 and a.flags.c_contiguous
    for bad, msg in ((np.zeros(4), r"x: shape \(4,\) must be \(3,\)"),
                     (np.zeros((3, 1)), r"shape \(3, 1\) must be \(3,\)"),
                     (1.0, r"shape \(\) must be \(3,\)"),
                     ("abc", "cannot be read as float64")):
        with pytest.raises(ValueError, match=msg):
            runtime.c_array(bad, "x", (3,))
    with pytest.raises(ValueError, match="must hold integers"):
        runtime.c_array(np.array([0.5, 1.0]), "idx", (2,), dtype=np.intc)
    out = np.zeros((2, 9))
    assert runtime.c_array(out, "log", (2, 9), out=True) is out
    for bad, msg in ((np.zeros((2, 9), np.float32), "dtype float32 must be float64"),
                     (np.zeros((2, 9), np.int8), "dtype int8 must be float64"),
                     (np.zeros((9, 2)).T, "C-contiguous"),
                     ([[0.0] * 9] * 2, "must be a numpy array")):
        with pytest.raises(ValueError, match=msg):
            runtime.c_array(bad, "log", (2, 9), out=True)
    ro = np.zeros((2, 9))
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        runtime.c_array(ro, "log", (2, 9), out=True)


def test_inner_law_refuses_broadcasts():
    """InnerLaw.step once broadcast a scalar over the state."""
    from flexbeam.testvectors import reference_law

    law = runtime.InnerLaw(reference_law())
    n = law.params.n
    u, _ = law.step(np.zeros(n), np.zeros(n), 0.0)
    assert u == 0.0
    with pytest.raises(ValueError, match=r"x: shape \(\) must be"):
        law.step(0.5, np.zeros(n), 0.0)
    with pytest.raises(ValueError, match="x_r: shape"):
        law.step(np.zeros(n), np.zeros((2, n)), 0.0)


def test_status_messages():
    assert runtime.status_message(0) == "ok"
    assert "partition" in runtime.status_message(8)
    assert "inconsistent" in runtime.status_message(32 | 16)


# ------------------------------------------------------------------------- atomic outputs
def test_atomic_write_leaves_the_old_file_on_an_interruption(tmp_path):
    p = tmp_path / "results.csv"
    p.write_text("old complete run\n")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(p) as f:
            f.write("half of the new")
            raise KeyboardInterrupt
    assert p.read_text() == "old complete run\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["results.csv"]
    with atomic_write(p) as f:
        f.write("new\n")
    assert p.read_text() == "new\n" and len(list(tmp_path.iterdir())) == 1


# ----------------------------------------------------------------------- campaign folders
def _campaign(out, *extra, cases=3, seed=5, timeout=300, **kw):
    spec = out.parent / "spec.toml"
    spec.write_text("[campaign]\nduration = 0.3\n")
    cmd = [sys.executable, "-m", "flexbeam.cli", "campaign", str(CONFIGS / "hiwin-switching.toml"),
           "--cases", str(cases), "--seed", str(seed), "--spec", str(spec), "--out", str(out),
           "--workers", "1", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def test_campaign_folder_holds_one_run(tmp_path):
    from flexbeam.campaign.store import read_run

    out = tmp_path / "camp"
    r = _campaign(out)
    assert r.returncode == 0, r.stderr
    first = read_run(out)
    assert first["partial"] is None and set(first["files"]) >= {"results.csv", "summary.json"}
    r = _campaign(out, seed=6)                           # another run into the same folder
    assert r.returncode == 2 and "holds another campaign run" in r.stderr
    assert read_run(out)["run_id"] == first["run_id"]
    r = _campaign(out, "--force", seed=6)
    assert r.returncode == 0, r.stderr
    second = read_run(out)
    assert second["run_id"] != first["run_id"] and second["seed"] == 6
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seed"] == 6
    # a file of another run beside the manifest: the replay refuses it
    (out / "results.csv").write_text((out / "results.csv").read_text() + "\n")
    cmd = [sys.executable, "-m", "flexbeam.cli", "simulate", str(CONFIGS / "hiwin-switching.toml"),
           "--case-of", str(out), "0", "--controller", "c1", "--out", str(tmp_path / "replay")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "results.csv is not the file of run" in r.stderr
    (out / "campaign.json").write_text("{not json")
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "not a readable campaign manifest" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("bad, message", [
    (["--seed", "-1"], "--seed = -1: must be >= 0"),
    (["--scheduler", "foo"], "--scheduler = 'foo': must be tcp://HOST:PORT"),
    (["--workers", "300"], "--workers = 300: more than 4 x"),
])
def test_campaign_options_are_checked_before_any_work(tmp_path, bad, message):
    r = _campaign(tmp_path / "c", *bad)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_campaign_out_is_checked_before_any_work(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    r = _campaign(f)
    assert r.returncode == 2 and "is a file, not a folder" in r.stderr
    r = _campaign(tmp_path / "c", cases=10 ** 9)
    assert r.returncode == 2 and "GB" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("delay", [0.0, 0.5, 1.5, 3.0])   # after the first batch is done
def test_campaign_interrupted_leaves_the_old_run_or_a_marked_partial_one(tmp_path, delay):
    """SIGINT at several moments of a --force run over a complete one: afterwards the folder
    holds a verified complete run (the old one, or the new one if it finished) or a verified
    run marked partial, never a mix; the process ends promptly with 130 (or 0 if done)."""
    import time

    from flexbeam.campaign.store import read_run

    out = tmp_path / "camp"
    assert _campaign(out, cases=2).returncode == 0
    old = read_run(out)["run_id"]
    spec = tmp_path / "spec.toml"
    cmd = [sys.executable, "-m", "flexbeam.cli", "campaign", str(CONFIGS / "hiwin-switching.toml"),
           "--cases", "400", "--seed", "9", "--spec", str(spec), "--out", str(out),
           "--workers", "2", "--batch-size", "2", "--force", "--progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    chunks = []
    reader = threading.Thread(target=lambda: chunks.extend(iter(
        lambda: os.read(p.stderr.fileno(), 4096), b"")), daemon=True)
    reader.start()
    t_start = time.monotonic()
    while b"case/s" not in b"".join(chunks) and b"case]" not in b"".join(chunks):
        assert p.poll() is None and time.monotonic() - t_start < 120, b"".join(chunks)
        time.sleep(0.05)                    # the progress bar shows the first finished cases
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    t0 = time.monotonic()
    p.wait(timeout=60)
    waited = time.monotonic() - t0
    reader.join(timeout=10)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode in (130, 0), err
    assert "Traceback" not in err
    assert waited < 15, f"{waited:.1f} s to stop"
    meta = read_run(out)                                 # verifies every file's digest
    if meta["run_id"] == old:
        assert meta["partial"] is None
    else:
        assert meta["seed"] == 9
        # a Ctrl-C that comes while the files are written is held until they are complete:
        # a complete run, exit 130
        assert meta["partial"] in (None, "interrupted")
        assert meta["partial"] is None or p.returncode == 130
        rows = read_table_rows(out)
        assert len({r["case_id"] for r in rows}) == meta["cases_done"]


def read_table_rows(out):
    from flexbeam.campaign import read_table

    return read_table(out / "results.csv")


# ------------------------------------------------------------- CLI numbers and disturbances
NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "-1", "0", "1e-4", "0.4", "1", "11.74",
           "3000", "1e9", "abc", ""]


@settings(max_examples=300, deadline=None, derandomize=True)
@given(kind=st.sampled_from(["none", "constant", "step", "sine", "square", "random",
                             "adversarial", "bogus"]),
       a=st.sampled_from(NUMBERS), b=st.sampled_from(NUMBERS),
       form=st.sampled_from(["{k}", "{k}:{a}", "{k}:{a}@{b}", "{k}:{a},{b}@1"]))
def test_fuzz_disturbance_specs(kind, a, b, form):
    """Any spec gives a disturbance with finite, sane fields, or a ValueError naming the spec;
    never another exception, NaN or a value of 1e308."""
    from flexbeam.simulation import parse_disturbance

    spec = form.format(k=kind, a=a, b=b)
    try:
        d = parse_disturbance(spec, 2.2)
    except ValueError as exc:
        assert repr(spec) in str(exc)
        return
    try:
        d.check_sample_rate(5000.0)
    except ValueError as exc:
        assert "Nyquist" in str(exc)
        return
    assert np.isfinite(d.amplitude) and 0 <= d.amplitude <= 1000
    assert np.isfinite(d.parameter) and (d.kind not in ("sine", "square") or d.parameter < 2500)
    assert np.all(np.isfinite(d.samples(np.linspace(0, 1, 101))))


@pytest.mark.parametrize("argv, message", [
    (["--duration", "inf"], "--duration = inf: must lie in"),
    (["--duration", "1e-4"], "--duration = 0.0001: must lie in"),
    (["--duration", "1e7"], "--duration = 10000000.0: must lie in"),
    (["--disturbance", "square:nan@1"], "amplitude A = nan"),
    (["--disturbance", "constant:1e308"], "amplitude A = 1e+308"),
    (["--disturbance", "constant:inf"], "amplitude A = inf"),
    (["--disturbance", "random:nan"], "amplitude A = nan"),
    (["--disturbance", "random:-1"], "amplitude A = -1.0: must be finite, in [0, 1000] V"),
    (["--disturbance", "adversarial:-1"], "amplitude A = -1.0"),
    (["--disturbance", "adversarial:nan"], "amplitude A = nan"),
    (["--disturbance", "square:1@nan"], "frequency F = nan"),
    (["--disturbance", "sine:1@1e9"], "below the Nyquist frequency 2500 Hz"),
    (["--target", "square:nan,0.4@1"], "--target = 'square:nan,0.4@1'"),
    (["--target", "1e9"], "position 1000000000.0 must lie in the X' base-position range"),
    (["--seed", "-1"], "--seed = -1: must be >= 0"),
])
def test_simulate_refuses_bad_numbers_without_a_traceback(argv, message, capsys):
    from flexbeam.cli import main

    code = main(["simulate", str(CONFIGS / "hiwin-switching.toml"), "--controller", "c1", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err, err


@pytest.mark.parametrize("argv, message", [
    (["--sample-period", "0"], "--sample-period = 0.0: must lie in (0, 0.02]"),
    (["--sample-period", "inf"], "--sample-period = inf"),
    (["--sample-period", "nan"], "--sample-period = nan"),
    (["--plot", "x.xyz"], "--plot = 'x.xyz': the format '.xyz' must be one of"),
])
def test_plan_refuses_bad_numbers(argv, message, capsys):
    from flexbeam.cli import main

    code = main(["plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.4", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err, err


def test_model_plot_reports_the_file_it_writes(tmp_path, capsys):
    from flexbeam.cli import main

    assert main(["model", str(CONFIGS / "hiwin-switching.toml"), "--plot", str(tmp_path / "mplot")]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "mplot.png").is_file() and str(tmp_path / "mplot.png") in out


def test_case_of_refuses_run_options_it_would_ignore(tmp_path, capsys):
    from flexbeam.cli import main

    code = main(["simulate", str(CONFIGS / "hiwin-switching.toml"), "--controller", "c1", "--case-of",
                 str(tmp_path), "0", "--duration", "5", "--target", "0.2"])
    err = capsys.readouterr().err
    assert code == 2 and "do not give --duration, --target" in err


def test_explicit_build_checks_seed_and_out_first(tmp_path, capsys):
    from flexbeam.cli import main

    code = main(["explicit", "build", str(CONFIGS / "hiwin-switching.toml"), "--out",
                 str(tmp_path / "l.npz"), "--seed", "-1"])
    assert code == 2 and "--seed = -1: must be >= 0" in capsys.readouterr().err
    code = main(["explicit", "build", str(CONFIGS / "hiwin-switching.toml"), "--out", str(tmp_path)])
    assert code == 2 and "not a writable file path" in capsys.readouterr().err


def test_simulate_out_that_is_a_file_is_refused_before_the_run(tmp_path, capsys):
    from flexbeam.cli import main

    f = tmp_path / "f"
    f.write_text("x")
    code = main(["simulate", str(CONFIGS / "hiwin-switching.toml"), "--controller", "c1", "--out", str(f)])
    assert code == 2 and "is a file, not a folder" in capsys.readouterr().err


def test_plan_exits_3_when_the_result_is_a_fallback(capsys):
    """The stage at 0.40 m moving at 1.9 m/s towards the 0.41 m bound cannot stop in X'."""
    from flexbeam.cli import EXIT_FALLBACK, main

    code = main(["plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.0", "--from",
                 "0,0,0.40,1.9"])
    io = capsys.readouterr()
    assert code == EXIT_FALLBACK == 3 and "fallback" in io.out and "exit 3" in io.err
    assert main(["plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.4"]) == 0


def test_a_three_mode_lqr_config_can_be_planned():
    """Issue 12: the inter-sample LP of a modes = 3 config failed ("infeasible": HiGHS's
    presolve misreading an unbounded LP, since x = 0 lies in X'); it is solved again without
    presolve, and the plan is found."""
    import tomllib

    from flexbeam.config import parse_config
    from flexbeam.outer.reference import _second_derivative_bound
    from flexbeam.outer.timeoptimal import PlanStatus

    raw = tomllib.loads((CONFIGS / "hiwin-switching.toml").read_text())
    raw["model"]["modes"] = 3
    for k in ("gains", "lyapunov_weights"):
        del raw["inner"][k]
    raw["inner"]["lqr_weights"] = [1e4, 1, 1e4, 1, 1e4, 1, 1e6, 1e3]
    raw["inner"]["estimator"] = "differencing"
    cfg = parse_config(raw, source="m3")
    planner, design = planner_for(cfg)
    plan = planner.solve(planner.grid.rest_state(0.0), 0.4)
    assert plan.status == PlanStatus.OPTIMAL and 0.3 < plan.t_f < 1.0
    g = planner.grid
    bound = _second_derivative_bound(design.model, g.H, g.raw_lower, g.raw_upper, g.budget)
    assert np.all(np.isinf(bound[:2]) | (bound[:2] > 0))   # unbounded rows, not a failure
