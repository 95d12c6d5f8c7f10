"""flexbeam benchmarks: one command, one table, ratios to a baseline measured in the same run.

    python bench/run.py            (or: make bench)

Rows: the C inner-loop step (goal <= 100 ns) and the C explicit-law evaluation (goal <= 2 us),
against the baseline of the same run, a 4-state ZOH mat-vec in C; the same inner law through
the Python reference and ctypes; and the outer loop's replanning latency over a square wave.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def build_c() -> Path:
    build = ROOT / "build" / "bench"
    venv_cmake = Path(sys.executable).parent / "cmake"
    cmake = [str(venv_cmake)] if venv_cmake.exists() else ["cmake"]
    subprocess.run(cmake + ["-S", str(ROOT / "runtime"), "-B", str(build),
                            "-DCMAKE_BUILD_TYPE=Release", "-DFLEXBEAM_SANITIZE=OFF"],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run(cmake + ["--build", str(build), "--target", "bench_runtime"], check=True,
                   stdout=subprocess.DEVNULL)
    return build / "bench_runtime"


def c_timings(exe: Path) -> dict[str, float]:
    out = subprocess.run([str(exe), str(ROOT / "runtime" / "tests" / "vectors"), "2000000"],
                         check=True, capture_output=True, text=True).stdout
    return {line.split()[0]: float(line.split()[1]) for line in out.splitlines() if line.strip()}


def python_timings() -> dict[str, float]:
    from flexbeam import runtime
    from flexbeam.inner.law import inner_step
    from flexbeam.testvectors import inner_cases, reference_law

    p = reference_law()
    x, xr, ur, dh = inner_cases(p, 2000, seed=1)
    law = runtime.InnerLaw(p)
    t0 = time.perf_counter()
    for k in range(len(x)):
        law.step(x[k], xr[k], ur[k])
    t_ctypes = (time.perf_counter() - t0) / len(x) * 1e9
    t0 = time.perf_counter()
    for k in range(500):
        inner_step(p, dh[k], x[k], xr[k], ur[k])
    t_py = (time.perf_counter() - t0) / 500 * 1e9
    t0 = time.perf_counter()
    inner_step(p, dh, x, xr, ur)
    t_vec = (time.perf_counter() - t0) / len(x) * 1e9
    return {"inner step via ctypes (one call)": t_ctypes,
            "inner step, Python reference (one state)": t_py,
            "inner step, Python reference (vectorised, per state)": t_vec}


def replan_timings() -> dict[str, float]:
    """Outer loop: a 60 s square wave 0 <-> 0.4 m every 15 s at T = 20 ms, Ts = 5 ms."""
    from flexbeam import load_config
    from flexbeam.outer.replanner import Replanner
    from flexbeam.outer.setup import planner_for

    cfg = load_config(ROOT / "configs" / "hiwin-switching.toml")
    planner, _ = planner_for(cfg, sample_period=0.005)
    r = Replanner(planner, 0.02)
    r.start(planner.grid.rest_state(0.0), 0.4)
    changes = []
    for k in range(1, 3000):
        target = 0.4 if (k * 0.02) % 30 < 15 else 0.0
        seg = r.advance(target)
        if seg.status == "optimal":
            changes.append(seg.latency_s)
    lat = np.array(r.latencies) * 1e9
    return {"replan per period, median (goal <= 1 ms)": float(np.median(lat)),
            "replan per period, p99": float(np.percentile(lat, 99)),
            "replan per period, max (goal <= 5 ms)": float(lat.max()),
            "replan at a target change, first (cold)": changes[0] * 1e9,
            "replan at a target change, later (median)": float(np.median(changes[1:])) * 1e9}


def closed_loop_timings() -> list[tuple[str, float, float]]:
    """30 s runs on the 3-mode plant: C1 with the fast loop in C, C1 step by step from Python,
    C3 by scipy solve_ivp (the plant under the PID as one ODE), and C3 as the simulator runs it
    (the PID on the C fast loop, and the Python PID command stepping the C plant). Returns
    (name, wall s, real-time ratio)."""
    from scipy.integrate import solve_ivp

    from flexbeam import load_config
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.setup import planner_for
    from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1
    from flexbeam.simulation.truth import truth_model

    cfg = load_config(ROOT / "configs" / "hiwin-switching.toml")
    design = design_inner(cfg)
    target = parse_target("square:0,0.4@15")
    none = parse_disturbance("none", cfg.disturbance_bound)
    rows = []
    for engine, name in (("c", "C1 30 s, fast loop in C (goal >= 500x real time)"),
                         ("python", "C1 30 s, the C pieces composed per sample from Python")):
        t0 = time.perf_counter()
        simulate_c1(cfg, duration=30.0, target=target, disturbance=none, engine=engine,
                    design=design)
        wall = time.perf_counter() - t0
        rows.append((name, wall, 30.0 / wall))
    planner, _ = planner_for(cfg, design=design)
    simulate_c1(cfg, duration=1.0, target=target, disturbance=none, design=design,
                planner=planner)                  # warm the caches of the planner's grid
    t0 = time.perf_counter()
    simulate_c1(cfg, duration=30.0, target=target, disturbance=none, design=design,
                planner=planner)
    wall = time.perf_counter() - t0
    rows.append(("C1 30 s, fast loop in C, planner built beforehand (as in a campaign)", wall,
                 30.0 / wall))
    # C3 as one ODE: PID with the trapezoid reference, exact state, solve_ivp (RK45)
    from flexbeam.baselines.profiles import trapezoid

    m = truth_model(cfg)
    M, k = cfg.stage.mass, cfg.stage.force_constant
    ref_up = trapezoid(0.0, 0.4, 0.0, 2.0, 14.0)
    ref_dn = trapezoid(0.4, 0.0, 15.0, 2.0, 14.0)

    def rhs(t, y):
        x, integ = y[:-1], y[-1]
        p, v, a = ref_up(t) if t < 15 else ref_dn(t)
        e = x[-2] - p
        u = M / k * a - 12000 * e - 10000 * integ - 150 * (x[-1] - v)
        u = min(max(u, -cfg.stage.input_limit), cfg.stage.input_limit)
        return np.r_[m.A @ x + m.B[:, 0] * u, e]

    t0 = time.perf_counter()
    solve_ivp(rhs, (0, 30), np.zeros(m.n_states + 1), rtol=1e-8, atol=1e-11, max_step=1e-3)
    wall = time.perf_counter() - t0
    rows.append(("C3 30 s, scipy solve_ivp (RK45, rtol 1e-8)", wall, 30.0 / wall))
    # C3 as the simulator runs it: the motor PID on the C fast loop, and on the Python loop
    from flexbeam.baselines import BASELINES
    from flexbeam.simulation.run import simulate_baseline

    for engine, name in (("c", "C3 30 s, PID on the C fast loop (flexbeam_pid_run)"),
                         ("python", "C3 30 s, Python PID command on the C plant")):
        t0 = time.perf_counter()
        simulate_baseline(cfg, BASELINES["c3"](), duration=30.0, target=target,
                          disturbance=none, design=design, engine=engine)
        wall = time.perf_counter() - t0
        rows.append((name, wall, 30.0 / wall))
    return rows


def main() -> int:
    exe = build_c()
    c = c_timings(exe)
    base = c["flexbeam_propagate_n4"]
    rows = [("baseline: C ZOH step, 4 states", base),
            ("C flexbeam_inner_step (goal <= 100 ns)", c["flexbeam_inner_step"]),
            (f"C explicit law, median ({int(c['flexbeam_pwa_regions'])} regions; goal <= 2 us)",
             c["flexbeam_pwa_evaluate_median"]),
            ("C explicit law, 99.9th percentile", c["flexbeam_pwa_evaluate_p999"]),
            ("C explicit law, worst (includes OS preemption)", c["flexbeam_pwa_evaluate_max"])]
    rows += list(python_timings().items())
    rows += list(replan_timings().items())
    w = max(len(r[0]) for r in rows)
    print(f"{'benchmark':<{w}}  {'ns/call':>12}  {'x baseline':>11}")
    for name, t in rows:
        print(f"{name:<{w}}  {t:12.1f}  {t / base:11.2f}")
    cl = closed_loop_timings()
    base_wall = cl[0][1]
    print()
    print(f"{'closed loop':<{w}}  {'wall (s)':>12}  {'x real time':>11}  {'x C loop':>9}")
    for name, wall, ratio in cl:
        print(f"{name:<{w}}  {wall:12.3f}  {ratio:11.1f}  {wall / base_wall:9.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
