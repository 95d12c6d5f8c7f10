"""flexbeam export: the generated C99 folder compiles strictly, links nothing it must not, and
reproduces the Python closed loop sample for sample (software in the loop)."""

import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIGS

STRICT = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"
CONTROLLER_OBJECTS = ("propagate.o", "inner.o", "locate.o", "controller.o", "status.o",
                      "flexbeam_controller_data.o")
pytestmark = pytest.mark.skipif(not all(shutil.which(t) for t in ("make", "nm", "objdump")),
                                reason="needs make, nm and objdump")


@pytest.fixture(scope="module")
def demo_law(hiwin):
    """The explicit law of the demo move 0 -> 0.4 m alone (built in seconds)."""
    from flexbeam.outer.explicit import build_explicit_law
    from flexbeam.outer.setup import planner_for

    planner, _ = planner_for(hiwin, sample_period=hiwin.outer.period)
    law = build_explicit_law(planner, samples=0, trajectory_moves=0, moves_between=(0.0, 0.4),
                             seed=1, progress=False)
    return planner, law


def _build(folder, cc="cc"):
    r = subprocess.run(["make", "-C", str(folder), f"CC={cc}", f"CFLAGS={STRICT}"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    return folder / "example"


@pytest.fixture(scope="module")
def exported(tmp_path_factory, hiwin, demo_law):
    from flexbeam.export import export_controller

    folder = tmp_path_factory.mktemp("export") / "c1"
    result = export_controller(hiwin, folder, law=demo_law[1], law_source="demo law")
    return result, _build(folder)


def _run(example, *args):
    r = subprocess.run([str(example), *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = example.parent / "log.csv"
    return np.genfromtxt(out, delimiter=",", names=True), r.stderr


def test_folder_is_self_contained(exported, hiwin):
    result, _ = exported
    names = set(result.files)
    assert {"flexbeam.h", "flexbeam_sim.h", "flexbeam_controller_data.h",
            "flexbeam_controller_data.c", "example.c", "CMakeLists.txt", "Makefile",
            "README.md"} <= names
    text = (result.folder / "flexbeam_controller_data.c").read_text()
    assert "sha256 " + result.config_sha256 in text and str(hiwin.source) in text
    assert "commit " in text and "static const flexbeam_real fbd_K[4]" in text
    assert "precision: double" in text
    assert "flexbeam_controller_init" in (result.folder / "README.md").read_text()


def test_controller_objects_link_no_allocation_no_io_no_mutable_globals(exported):
    """nm: the controller's objects call no function outside the controller but fabs and the
    block copies a compiler may emit (memcpy, memset, memmove: GCC requires them of every
    freestanding target): no malloc, free, printf, no stdio; and no writable data (D, B)."""
    result, _ = exported
    undefined, writable = set(), []
    for obj in CONTROLLER_OBJECTS:
        r = subprocess.run(["nm", "-u", str(result.folder / obj)], capture_output=True,
                           text=True, check=True)
        undefined |= {line.split()[-1] for line in r.stdout.splitlines() if line.strip()}
        # objects in writable sections (.data, .bss, common); const data with pointers sits in
        # .data.rel.ro, read-only after relocation
        r = subprocess.run(["objdump", "-t", str(result.folder / obj)], capture_output=True,
                           text=True, check=True)
        for line in r.stdout.splitlines():
            parts = line.split()
            if len(parts) >= 6 and " O " in line:
                section = parts[-3]
                if section in (".data", ".bss", "*COM*") or section.startswith((".data.", ".bss.")) \
                        and not section.startswith(".data.rel.ro"):
                    writable.append((obj, parts[-1], section))
    outside = ({s for s in undefined if not s.startswith("flexbeam_")}
               - {"fabs", "memcpy", "memset", "memmove"})
    assert not outside, outside
    assert not {"malloc", "free", "printf", "fprintf", "calloc"} & undefined
    assert not writable, writable


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang is not installed")
def test_compiles_with_clang(exported, tmp_path, hiwin, demo_law):
    from flexbeam.export import export_controller

    folder = tmp_path / "clang"
    shutil.copytree(exported[0].folder, folder)
    subprocess.run(["make", "-C", str(folder), "clean"], check=True, capture_output=True)
    _build(folder, cc="clang")
    single = export_controller(hiwin, tmp_path / "clang-float", law=demo_law[1],
                               precision="float")
    _build(single.folder, cc="clang")


def test_cmake_build(exported, tmp_path):
    cmake = shutil.which("cmake") or str(__import__("pathlib").Path(sys.executable).parent / "cmake")
    folder = tmp_path / "src"
    shutil.copytree(exported[0].folder, folder)
    r = subprocess.run([cmake, "-S", str(folder), "-B", str(tmp_path / "build")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([cmake, "--build", str(tmp_path / "build")], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "build" / "example").is_file()


@pytest.mark.parametrize("disturbance", [0.0, 1.0, 2.0])
def test_two_rate_loop_reproduces_python_bit_for_bit(exported, demo_law, hiwin, disturbance):
    """The exported controller (inner law on the Kalman filter, explicit law, its plan tails)
    against the C plant equals `flexbeam simulate --controller c1 --law` (`simulate_c1`'s
    default outer loop with a law: the C controller's own outer step) bit for bit on every
    sample of the demo move: u, u_r, the positions and the statuses, with no disturbance, 1 V
    and 2 V. The periods where the law has no region are served by the plan tail in both.
    Python's other fallback (`law_fallback="planner"`, the online planner, numpy's
    propagation of x_r) gives the same u_r to solver precision (the principle of
    optimality), but u deviates by volts at 0 V and 2 V (docs/paper-notes.md N32)."""
    from flexbeam.simulation.closed_loop import simulate_c1
    from flexbeam.simulation.disturbance import Disturbance
    from flexbeam.simulation.run import simulate

    _, example = exported
    log, err = _run(example, "--duration", "1", "--target", "0.4", "--disturbance",
                    repr(disturbance), "--out", str(example.parent / "log.csv"))
    dist = Disturbance("constant", disturbance) if disturbance else Disturbance("none")
    kw = dict(duration=1.0, target=lambda t: 0.4, disturbance=dist, law=demo_law[1])
    py = simulate(hiwin, "c1", **kw)                   # what `flexbeam simulate --law` runs
    assert len(log) == len(py.t) == 5000
    e = py.explicit
    assert e["fallback"] == "controller" and e["fell_back"] >= 1          # tails exercised
    assert e["served_by_tail"] == e["fell_back"] and e["braked"] == e["held"] == 0
    assert f"law {e['served']}, at rest {e['at_rest']}, fallbacks: tail {e['fell_back']}, " \
        "brake 0, hold 0" in err, err
    for a, b in (("u", "u"), ("u_r", "u_r"), ("base_position", "base_position"),
                 ("tip_position", "tip_position"), ("tip_deflection", "tip_deflection")):
        assert np.array_equal(log[a], py.log[b]), (a, np.max(np.abs(log[a] - py.log[b])))
    assert np.array_equal(log["status"].astype(int), py.log["status"])
    assert abs(log["tip_position"][-1] - 0.4) < 1e-4        # the move is done
    if disturbance == 1.0:
        online = simulate_c1(hiwin, law_fallback="planner", **kw)
        assert online.explicit["fallback"] == "planner"
        np.testing.assert_allclose(online.log["u_r"], py.log["u_r"], rtol=0, atol=1e-10)
        with pytest.raises(ValueError, match="law_fallback = 'tails'"):
            simulate_c1(hiwin, law_fallback="tails", **kw)


def test_inner_loop_on_a_fixed_reference_reproduces_the_fast_loop(tmp_path, hiwin):
    """Without a law: the exported inner loop holds x_r at rest at the target, against
    runtime.FastLoop (the Python closed loop's fast loop) with the same reference."""
    from flexbeam import runtime
    from flexbeam.export import export_controller
    from flexbeam.inner.design import design_inner
    from flexbeam.simulation.closed_loop import fast_loop_setup
    from flexbeam.simulation.disturbance import Disturbance

    result = export_controller(hiwin, tmp_path / "inner")
    example = _build(result.folder)
    target, d = 0.002, 0.5
    log, err = _run(example, "--duration", "0.2", "--target", str(target), "--disturbance",
                    str(d), "--out", str(example.parent / "log.csv"))
    design = design_inner(hiwin)
    _, kw = fast_loop_setup(hiwin, design, Disturbance("constant", d))
    loop = runtime.FastLoop(**kw)
    per = int(round(hiwin.outer.period * design.sample_rate))
    rest = np.zeros(design.model.n_states)
    rest[-2] = target
    logs = []
    for k in range(len(log) // per):
        loop.set_reference(kw["x_ref0"] if k == 0 else rest)
        logs.append(loop.run(np.zeros(per), np.full(per, d))[0])
    want = np.vstack(logs)
    assert len(want) == len(log) == 1000
    np.testing.assert_allclose(log["u"], want[:, 0], rtol=0, atol=1e-9)
    assert np.max(np.abs(log["u"])) > 1.0                   # the step is tracked, not idle
    assert abs(log["base_position"][-1] - target) < 1e-4


def test_exported_youla_filter_runs_as_the_binding_does(tmp_path):
    """A config with a Youla filter on the innovation and on u_r: the exported inner loop (its
    filter in exact-size static arrays, QB with three columns) equals runtime.FastLoop fed by
    the binding, and the filter acts (the input differs from the same law without it). This
    run holds u_r at 0; the feedforward's arithmetic is checked against Python in
    test_inner_estimator.py."""
    from dataclasses import replace

    from flexbeam import load_config, runtime
    from flexbeam.export import export_controller
    from flexbeam.inner.design import design_inner
    from flexbeam.simulation.closed_loop import fast_loop_setup
    from flexbeam.simulation.disturbance import Disturbance

    text = (CONFIGS / "hiwin-certified.toml").read_text().replace("[outer]", (
        "youla_corners = [500.0, 50.0]\nyoula_resonances = [72.5]\n"
        "youla_gains_tip = [2000, -1500, 800, 300, -200]\n"
        "youla_gains_base = [400, -300, 200, 100, 50]\n"
        "youla_gains_reference = [0.3, -0.2, 0.1, 0.05]\n\n[outer]"))
    path = tmp_path / "youla.toml"
    path.write_text(text)
    cfg = load_config(path)
    result = export_controller(cfg, tmp_path / "inner")
    data = (result.folder / "flexbeam_controller_data.c").read_text()
    assert "youla_A" in data
    assert re.search(r"youla_B\[36\]", data) and re.search(r"youla_D\[3\]", data)
    example = _build(result.folder)
    target, d = 0.002, 0.5
    log, _ = _run(example, "--duration", "0.2", "--target", str(target), "--disturbance",
                  str(d), "--out", str(example.parent / "log.csv"))
    design = design_inner(cfg)
    per = int(round(cfg.outer.period * design.sample_rate))
    rest = np.zeros(design.model.n_states)
    rest[-2] = target

    def fast(des):
        _, kw = fast_loop_setup(cfg, des, Disturbance("constant", d))
        loop = runtime.FastLoop(**kw)
        logs = []
        for k in range(len(log) // per):
            loop.set_reference(kw["x_ref0"] if k == 0 else rest)
            logs.append(loop.run(np.zeros(per), np.full(per, d))[0])
        return np.vstack(logs)[:, 0]

    np.testing.assert_allclose(log["u"], fast(design), rtol=0, atol=1e-9)
    plain = replace(design, estimator=replace(design.estimator, youla=None))
    assert np.max(np.abs(log["u"] - fast(plain))) > 1e-3


# ------------------------------------------------------------------------- bad input
def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flexbeam.cli", "export", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def law_file(tmp_path_factory, demo_law):
    path = tmp_path_factory.mktemp("law") / "law.npz"
    demo_law[1].save(path)
    return path


def test_law_of_another_config_is_refused(tmp_path, law_file):
    other = tmp_path / "other.toml"
    text = (CONFIGS / "hiwin-switching.toml").read_text()
    assert "input_limit = 10.0" in text
    other.write_text(text.replace("input_limit = 10.0", "input_limit = 9.0"))
    r = _cli(other, "--law", law_file, "--out", tmp_path / "out")
    assert r.returncode == 2 and "built for another design" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_corrupt_or_truncated_law_is_refused(tmp_path, law_file):
    data = law_file.read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(data[: len(data) // 2])
    r = _cli(CONFIGS / "hiwin-switching.toml", "--law", bad, "--out", tmp_path / "out")
    assert r.returncode == 2 and "not an explicit-law file" in r.stderr, r.stderr
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(flipped))
    r = _cli(CONFIGS / "hiwin-switching.toml", "--law", bad, "--out", tmp_path / "out")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out").exists()


def test_bad_out_folder(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    r = _cli(CONFIGS / "hiwin-switching.toml", "--out", a_file)
    assert r.returncode == 2 and "is a file" in r.stderr, r.stderr
    r = _cli(CONFIGS / "hiwin-switching.toml", "--out", a_file / "sub")       # a folder inside a file
    assert r.returncode == 2 and "is a file" in r.stderr and "Traceback" not in r.stderr, \
        r.stderr
    full = tmp_path / "full"
    full.mkdir()
    (full / "mine.txt").write_text("keep")
    r = _cli(CONFIGS / "hiwin-switching.toml", "--out", full)
    assert r.returncode == 2 and "not empty" in r.stderr, r.stderr
    assert [p.name for p in full.iterdir()] == ["mine.txt"]
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if not __import__("os").access(locked, __import__("os").W_OK):    # not as root
            r = _cli(CONFIGS / "hiwin-switching.toml", "--out", locked / "out")
            assert r.returncode == 2 and "not writable" in r.stderr, r.stderr
    finally:
        locked.chmod(0o700)


def test_sizes_beyond_the_compile_time_limits(hiwin, tmp_path, monkeypatch):
    """A design beyond a C limit is refused at export, never as code that fails later."""
    from flexbeam import export

    monkeypatch.setattr(export, "MAX_CONSTRAINTS", 3)
    with pytest.raises(export.ExportError, match="constrained outputs = 4: must be in 1..3"):
        export.export_controller(hiwin, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_limits_agree_with_the_header():
    """The export's copies of the C limits equal flexbeam.h's (a mismatch would generate data
    the compiled controller refuses)."""
    import re

    from flexbeam import export, runtime

    text = (export.runtime_source_root() / "include" / "flexbeam.h").read_text()
    value = {k: int(v) for k, v in re.findall(r"#define FLEXBEAM_(\w+) (\d+)\b", text)}
    assert value["MAX_CONSTRAINTS"] == export.MAX_CONSTRAINTS
    assert value["MAX_PLAN"] == export.MAX_PLAN
    assert value["MAX_STATES"] == runtime.MAX_STATES
    assert value["LAYOUT_VERSION"] == runtime.LAYOUT_VERSION


def test_float_controller_against_the_double_closed_loop(tmp_path, hiwin, demo_law):
    """--float float: the design rounded to single precision, the controller built with
    -DFLEXBEAM_FLOAT (strict flags), the plant in double. Not sample for sample: u_r within
    1e-4 V and the move's metrics within the stated margins of the double run (measured
    figures in docs/paper-notes.md)."""
    from flexbeam.analysis.metrics import move_metrics
    from flexbeam.export import export_controller
    from flexbeam.simulation.closed_loop import simulate_c1
    from flexbeam.simulation.disturbance import Disturbance

    result = export_controller(hiwin, tmp_path / "f", law=demo_law[1], precision="float")
    text = (result.folder / "flexbeam_controller_data.c").read_text()
    assert "static const flexbeam_real fbd_K[4]" in text and "precision: float" in text
    assert "FLEXBEAM_DEFINES = -DFLEXBEAM_FLOAT" in (result.folder / "Makefile").read_text()
    example = _build(result.folder)
    log, err = _run(example, "--duration", "1", "--target", "0.4", "--disturbance", "1.0",
                    "--out", str(example.parent / "log.csv"))
    py = simulate_c1(hiwin, duration=1.0, target=lambda t: 0.4,
                     disturbance=Disturbance("constant", 1.0), law=demo_law[1])
    assert len(log) == 5000 and "brake 0, hold 0" in err, err
    np.testing.assert_allclose(log["u_r"], py.log["u_r"], rtol=0, atol=1e-4)
    c = {k: log[k] for k in log.dtype.names}
    mc = move_metrics(log["t"], c, 0, len(log), hiwin)
    mp = move_metrics(py.t, py.log, 0, len(py.t), hiwin)
    assert mc["violations"] == mp["violations"]
    assert abs(mc["settling_time"] - mp["settling_time"]) <= 2e-3
    assert abs(mc["peak_tip_deflection"] / mp["peak_tip_deflection"] - 1) < 0.01
    assert abs(mc["iae"] / mp["iae"] - 1) < 0.01
    assert abs(log["tip_position"][-1] - 0.4) < 1e-4


@pytest.fixture(scope="module")
def realtime_runner(exported, demo_law, hiwin):
    """flexbeam-rt built in the exported folder, and the SIL run its log must replay."""
    from flexbeam.simulation.closed_loop import simulate_c1
    from flexbeam.simulation.disturbance import Disturbance

    folder = exported[0].folder
    r = subprocess.run(["make", "-C", str(folder), "flexbeam-rt"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    py = simulate_c1(hiwin, duration=1.0, target=lambda t: 0.4,
                     disturbance=Disturbance("constant", 1.0), law=demo_law[1])
    return folder / "flexbeam-rt", py


def _run_rt(runner, out, *extra):
    r = subprocess.run([str(runner), "--duration", "1", "--target", "0.4", "--disturbance",
                        "1.0", "--out", str(out), *extra], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode in (0, 3), r.stdout + r.stderr       # 3: deadline misses, reported
    assert "wake-up latency inner" in r.stdout and "compute outer step" in r.stdout, r.stdout
    return np.genfromtxt(out, delimiter=",", names=True), r.stdout


def test_realtime_runner_log_replays_the_sil_run(realtime_runner, hiwin):
    """flexbeam-rt: three periodic threads (plant, inner, outer; plans through a double
    buffer). The plant emulation is in lockstep with the inner loop and the inner loop with
    the outer one, so whatever the latencies and deadline misses (measured, printed, not
    asserted), its log is the SIL run, and so `flexbeam simulate --law`'s, bit for bit: the
    same u and u_r on every sample and the same move metrics."""
    from flexbeam.analysis.metrics import move_metrics

    runner, py = realtime_runner
    log, _ = _run_rt(runner, runner.parent / "rt.csv")
    assert len(log) == len(py.t)
    for k in ("u", "u_r", "tip_position", "base_position"):
        assert np.array_equal(log[k], py.log[k]), (k, np.max(np.abs(log[k] - py.log[k])))
    mc = move_metrics(log["t"], {k: log[k] for k in log.dtype.names}, 0, len(log), hiwin)
    mp = move_metrics(py.t, py.log, 0, len(py.t), hiwin)
    for k in ("violations", "settling_time", "peak_tip_deflection", "steady_state_error"):
        assert mc[k] == mp[k], (k, mc[k], mp[k])


@pytest.mark.parametrize("stall", [("--stall-outer", "5,70"), ("--stall-inner", "510,70"),
                                   ("--stall-outer", "12,25")])
def test_realtime_runner_log_replays_the_sil_run_when_a_thread_is_late(realtime_runner, stall):
    """A late outer thread (its plan for the next period not ready: it used to hold the
    reference) or a late inner thread (more than a period behind: the outer thread used to
    overwrite the slot it had not read yet) does not change the log: the waits are counted
    and the deadline misses reported (exit 3), the samples are the SIL run's. A busy machine
    did the same by chance (3.6e-11 V in u, session 10); the stalls of 70 ms (3.5 periods)
    and 25 ms make it deterministic."""
    runner, py = realtime_runner
    log, stdout = _run_rt(runner, runner.parent / "rt-stall.csv", *stall)
    waited = "inner for a plan" if stall[0] == "--stall-outer" else "outer for a free slot"
    assert f"{waited} 0 polls" not in stdout, stdout
    assert "deadline misses: inner 0, outer 0;" not in stdout, stdout
    for k in ("u", "u_r", "tip_position", "base_position"):
        assert np.array_equal(log[k], py.log[k]), (k, np.max(np.abs(log[k] - py.log[k])))


def test_realtime_runner_refuses_a_bad_stall(realtime_runner, tmp_path):
    runner, _ = realtime_runner
    for bad in ("10", "-1,5", "3,0", "3,nan"):
        r = subprocess.run([str(runner), "--stall-outer", bad, "--out", str(tmp_path / "x")],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "--stall-outer" in r.stderr and bad in r.stderr, r.stderr
        assert not (tmp_path / "x").exists()


def test_cli_json(tmp_path):
    import json

    r = _cli(CONFIGS / "hiwin-switching.toml", "--out", tmp_path / "c", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["regions"] == 0 and d["precision"] == "double" and d["estimated"] is True
    assert "flexbeam_rt.c" in d["files"] and (tmp_path / "c" / "example.c").is_file()
    r = _cli(CONFIGS / "hiwin-switching.toml", "--out", tmp_path / "c", "--float", "half")
    assert r.returncode == 2 and "--float" in r.stderr


def test_export_is_the_same_whatever_the_cache_state(tmp_path):
    """`flexbeam export` of configs/hiwin-switching.toml in fresh processes with the persistent caches
    off, cold (computed and written) and warm (read back: roots, sampled check, mu*, the
    inter-sample bound, the solvers where scipy.linalg is not loaded): the generated data
    files are the same, byte for byte (every array printed with 17 digits)."""
    import os

    def export(cache, name):
        env = dict(os.environ, FLEXBEAM_CACHE=cache)
        r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "export",
                            str(CONFIGS / "hiwin-switching.toml"), "--out", str(tmp_path / name)],
                           env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return {p.name: p.read_bytes() for p in sorted((tmp_path / name).iterdir())
                if p.name.endswith("_data.c")}

    plain = export("off", "off")
    cold = export(str(tmp_path / "cache"), "cold")
    assert (tmp_path / "cache").is_dir() and any((tmp_path / "cache").iterdir())
    warm = export(str(tmp_path / "cache"), "warm")
    assert set(plain) == {"flexbeam_controller_data.c", "flexbeam_plant_data.c"}
    assert cold == plain and warm == plain
