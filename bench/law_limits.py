"""Targeted check of an explicit law near the base-position limits (issue 13): targets within D of p_min or p_max.

    python bench/law_limits.py LAW.npz [--config configs/hiwin.toml] [--samples 2000]
                               [--seed 1] [--within 0.003] [--json]

The uniform check (``flexbeam explicit check``) draws targets over the whole base range, so
the points where a base limit is active in the online problem (the target within a few mm
of a limit) are rare there: 6 in 10^5 on the 3 % law. This draws :math:`\\theta` uniform in
the law's box as that check does, but the target uniform within ``--within`` metres of one
of the two (tightened) base limits, each side with probability 1/2, and compares the law's C
point location with the online planner at each point (the same comparison as the check,
:func:`flexbeam.outer.law_check._compare`). It prints the counts (``feasible``, ``located``,
``outside`` with ``refused_base_limits``, ``located_infeasible``), ``max_deviation`` (V)
and ``same_time``, and lists the outside points (theta, target) with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    from flexbeam.config import load_config
    from flexbeam.outer.law import BASE_INDEX, ExplicitLaw, check_law_matches
    from flexbeam.outer.law_check import _compare
    from flexbeam.outer.setup import planner_for

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("law")
    ap.add_argument("--config", default=str(ROOT / "configs" / "hiwin.toml"))
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--within", type=float, default=3e-3,
                    help="largest distance (m) of the target from the limit")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.samples < 1:
        ap.error(f"--samples = {args.samples}: must be >= 1")
    if not args.within > 0:
        ap.error(f"--within = {args.within}: must be > 0")
    law = ExplicitLaw.load(args.law)
    cfg = load_config(args.config)
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    check_law_matches(law, planner, args.law)
    g = planner.grid
    lo, hi = float(g.lower[BASE_INDEX]), float(g.upper[BASE_INDEX])
    rng = np.random.default_rng(args.seed)
    thetas = rng.uniform(law.lower, law.upper, (args.samples, law.parameters))
    upper_side = rng.integers(0, 2, args.samples) == 1
    d = rng.uniform(0.0, min(args.within, hi - lo), args.samples)
    targets = np.where(upper_side, hi - d, lo + d)
    t0 = time.perf_counter()
    counts, dev = _compare(law, planner, thetas, targets)
    feasible, located, outside, located_inf, same, refused = (int(v) for v in counts)
    # the outside points themselves (feasible online, not located by the law)
    points = []
    if outside:
        for th, p in zip(thetas, targets):
            x = np.array(th, float)
            x[BASE_INDEX] += p
            if law.evaluate(x, p)[1] < 0:
                planner.reset()
                if planner.minimum_time(x, p) is not None:
                    points.append({"theta": [float(v) for v in th], "target": float(p),
                                   "to_limit": float(min(hi - p, p - lo))})
    out = {"law": args.law, "samples": args.samples, "seed": args.seed,
           "within": args.within, "feasible": feasible, "located": located,
           "outside": outside, "refused_base_limits": refused,
           "not_in_partition": outside - refused, "located_infeasible": located_inf,
           "max_deviation": float(dev), "same_time": same / located if located else 0.0,
           "time_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(dict(out, outside_points=points), indent=1))
    else:
        print(" ".join(f"{k}={v}" for k, v in out.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
