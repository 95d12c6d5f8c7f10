"""The explicit law in the loop on campaign cases (issue 13): periods served inside its box, metrics against the online planner.

    python bench/law_campaign.py LAW.npz [--cases 300] [--seed 1] [--moves small|default]
        [--reference same-grid|default] [--config configs/hiwin-switching.toml]

Runs each campaign case twice with C1: its outer loop from the law (the C controller's outer
step, with its fallbacks) and from the online planner (on the law's grid ``Ts = T``, or with
``--reference default`` on C1's default grid).
For every period after the first, the law's parameter
:math:`\\theta = x_r - p_{ed}e_{p_b}` at the period start is classed inside or outside the
law's box; the table gives the periods inside the box that the law served (the must-show:
all of them) and those served outside it; the largest difference of u_r between the two runs
(all samples of all cases); per metric, the largest difference between the two runs of a
case; and the cases where a metric in metres differs by more than the case's sensor
quantum (a switching inner loop with a quantiser and friction can amplify a rounding-level
difference of u_r into such a difference). ``--moves small`` draws the
starts within the law's box around the target 0.2 m (the rest of the campaign's default
spec unchanged); ``default`` uses the default spec's moves.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: Metrics in metres (compared with the case's sensor quantum).
POSITIONS = ("peak_tip_deflection", "steady_state_error", "iae")


def main() -> int:
    from flexbeam.analysis.metrics import run_metrics
    from flexbeam.campaign.cases import METRIC_KEYS, Controllers, simulate_case
    from flexbeam.campaign.spec import load_spec, sample_case
    from flexbeam.config import load_config
    from flexbeam.outer.law import BASE_INDEX
    from flexbeam.outer.setup import load_law
    from flexbeam.outer.timeoptimal import PlanStatus

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("law")
    ap.add_argument("--config", default=str(ROOT / "configs" / "hiwin-switching.toml"))
    ap.add_argument("--cases", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--moves", choices=("small", "default"), default="small")
    ap.add_argument("--duration", type=float, default=1.5)
    ap.add_argument("--reference", choices=("same-grid", "default"), default="same-grid",
                    help="the online planner on the law's grid Ts = T, or on C1's default grid")
    args = ap.parse_args()
    cfg = load_config(args.config)
    law = load_law(cfg, args.law)
    from flexbeam.outer.setup import planner_for

    with_law = Controllers.build(cfg, law=law)
    if args.reference == "same-grid":      # the online planner on the law's grid Ts = T
        same, _ = planner_for(cfg, sample_period=cfg.outer.period, design=with_law.design)
        online = Controllers(cfg=cfg, design=with_law.design, planner=same, law=None)
    else:                                  # the online planner as C1 runs it by default
        online = Controllers.build(cfg)
    spec = load_spec(None)
    if args.moves == "small":
        reach = 0.9 * float(law.upper[BASE_INDEX])
        spec = dataclasses.replace(spec, start=(0.2 - reach, 0.2 + reach), target=(0.2, 0.2))
    periods = in_box = served_in_box = served_out = at_rest_in_box = 0
    diff = {k: 0.0 for k in METRIC_KEYS}
    none_mismatch = {k: 0 for k in METRIC_KEYS}
    quantum_max = u_r_max = 0.0
    cases_above = 0
    worst_case = {}
    t0 = time.perf_counter()
    for cid in range(args.cases):
        case = sample_case(spec, args.seed, cid, cfg.modes)
        quantum_max = max(quantum_max, case.sensor_resolution)
        rl, _, _ = simulate_case(with_law, case, "c1", args.duration)
        ro, _, _ = simulate_case(online, case, "c1", args.duration)
        for k in range(1, len(rl.x_ref)):
            theta = rl.x_ref[k].copy()
            theta[BASE_INDEX] -= case.target          # a constant target per case
            inside = bool(np.all(theta >= law.lower) and np.all(theta <= law.upper))
            served = rl.replan_status[k] == PlanStatus.OPTIMAL
            rest = rl.replan_status[k] == PlanStatus.AT_TARGET
            periods += 1
            in_box += inside
            served_in_box += inside and served
            at_rest_in_box += inside and rest
            served_out += served and not inside
        du = float(np.max(np.abs(rl.log["u_r"] - ro.log["u_r"])))
        u_r_max = max(u_r_max, du)
        ml, mo = run_metrics(rl, cfg), run_metrics(ro, cfg)
        above = any(ml[k] is not None and mo[k] is not None and k in POSITIONS
                    and abs(float(ml[k]) - float(mo[k])) > case.sensor_resolution
                    for k in METRIC_KEYS)
        cases_above += above
        for k in METRIC_KEYS:
            if ml[k] is None or mo[k] is None:      # e.g. not settled within the run
                none_mismatch[k] += (ml[k] is None) != (mo[k] is None)
                continue
            d = abs(float(ml[k]) - float(mo[k]))
            if d > diff[k]:
                diff[k] = d
                worst_case[k] = cid
    out = {"law": args.law, "regions": len(law.regions), "moves": args.moves,
           "reference": args.reference,
           "cases": args.cases, "seed": args.seed, "periods": periods,
           "periods_in_box": in_box, "served_in_box": served_in_box,
           "at_rest_in_box": at_rest_in_box,
           "fell_back_in_box": in_box - served_in_box - at_rest_in_box,
           "served_outside_box": served_out,
           "max_metric_difference": diff, "worst_case": worst_case,
           "metric_missing_in_one_run": none_mismatch,
           "largest_sensor_quantum": quantum_max, "max_u_r_difference": u_r_max,
           "cases_position_metric_beyond_quantum": cases_above, "wall_s": time.perf_counter() - t0}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
