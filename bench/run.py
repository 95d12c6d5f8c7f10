"""flexbeam benchmarks: one command, one table, ratios to a baseline measured in the same run.

    python bench/run.py            (or: make bench)

Rows: the C inner-loop step (goal <= 100 ns), against the baseline of the same run, a 4-state
ZOH mat-vec in C; and the same law through the Python reference and through ctypes.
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


def main() -> int:
    exe = build_c()
    c = c_timings(exe)
    base = c["flexbeam_propagate_n4"]
    rows = [("baseline: C ZOH step, 4 states", base),
            ("C flexbeam_inner_step (goal <= 100 ns)", c["flexbeam_inner_step"])]
    rows += list(python_timings().items())
    w = max(len(r[0]) for r in rows)
    print(f"{'benchmark':<{w}}  {'ns/call':>12}  {'x baseline':>11}")
    for name, t in rows:
        print(f"{name:<{w}}  {t:12.1f}  {t / base:11.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
