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

    cfg = load_config(ROOT / "configs" / "hiwin.toml")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
