"""C point location of an explicit law file (issue 13): median, 99.9th percentile and worst time per query.

    python bench/law_locate.py LAW.npz [--queries 5000] [--seed 1]

Writes the law's arrays and seeded queries (uniform in the law's box, targets uniform over
the base range) in the layout of ``runtime/tests/vectors/pwa.bin``
(:func:`flexbeam.testvectors.pwa_vectors`) and times ``flexbeam_pwa_reference_input`` on
them with ``runtime/bench/bench_runtime.c`` (200 passes; timer overhead included). That
layout has no exact base rows, so the C walk checks the base limits with the region-wide
ranges there: the walk's worst case with the rows adds at most ``worst_case_base_rows``
dot products (``flexbeam explicit info``).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))


def main() -> int:
    from run import build_c

    from flexbeam.outer.law import _TOL, BASE_INDEX, ExplicitLaw
    from flexbeam.testvectors import PWA_DBL_KEYS, PWA_INT_KEYS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("law")
    ap.add_argument("--queries", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    law = ExplicitLaw.load(args.law)
    ranged = ExplicitLaw.load(args.law)
    ranged.regions = [replace(r, base_rows=None) for r in law.regions]
    flat = ranged.flat()
    rng = np.random.default_rng(args.seed)
    out = [float(law.parameters), _TOL, float(args.queries)]
    for k in PWA_INT_KEYS + PWA_DBL_KEYS:
        v = np.asarray(flat[k], dtype=float).ravel()
        out += [float(v.size)] + list(v)
    located = 0
    for _ in range(args.queries):
        q = rng.uniform(law.lower, law.upper)
        b = rng.uniform(law.base_lower, law.base_upper)
        q[BASE_INDEX] += b
        u, region = ranged.evaluate(q, b)
        located += region >= 0
        out += list(q) + [b, u, float(region), 0.0 if region >= 0 else 8.0]
    exe = build_c()
    with tempfile.TemporaryDirectory() as d:
        shutil.copy(ROOT / "runtime" / "tests" / "vectors" / "inner.bin", d)
        np.asarray(out, dtype="<f8").tofile(Path(d) / "pwa.bin")
        res = subprocess.run([str(exe), d, "1000"], check=True, capture_output=True,
                             text=True).stdout
    c = {line.split()[0]: float(line.split()[1]) for line in res.splitlines() if line.strip()}
    print(f"law {args.law}: {len(law.regions)} regions, {law.storage_bytes()} bytes "
          f"({law.storage_bytes() / len(law.regions):.0f} per region); {args.queries} queries, "
          f"{located} located")
    print(f"C flexbeam_pwa_reference_input: median {c['flexbeam_pwa_evaluate_median']:.1f} ns, "
          f"p99.9 {c['flexbeam_pwa_evaluate_p999']:.1f} ns, worst "
          f"{c['flexbeam_pwa_evaluate_max']:.1f} ns (includes OS preemption)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
