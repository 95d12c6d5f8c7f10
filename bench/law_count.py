"""How many regions the complete explicit law of a box has per minimum horizon N, estimated from seeded samples without building it (issue 13).

    python bench/law_count.py [--config configs/hiwin.toml] [--points 4000] [--seed 1]
        [--box-scale 1.0] [--strata 8] [--stratified-share 0.5] [--inner 32]
        [--moves 300] [--law LAW.npz] [--records OLD.json] [--json OUT.json]

Draws ``--points`` parameters :math:`\\theta = x_r - p_{ed}e_{p_b}` in the law's box (X' scaled
by ``--box-scale``, :func:`flexbeam.outer.mpqp.parameter_box`): a share uniform in the box, the
rest (``--stratified-share``) stratified along the move length :math:`|\\theta_{p_b}|` in
``--strata`` geometric strata :math:`[s 2^{-k}, s 2^{-k+1}]` (the last down to 0), equal
points per stratum, the other coordinates uniform; short moves (small N) are then sampled
far more densely than their volume. At each point the relaxed planner of the law
(:func:`flexbeam.outer.mpqp.relaxed_planner`) gives the minimum horizon N, and DAQP on the
horizon-N problem of the complete builder (its rows, unit terminal rows) the optimal active
set: the critical region of the law that holds the point (kept by the builder, since the
point lies in :math:`F_N \\setminus F_{N-1}`). Its polytope in the normalised parameter
(:func:`flexbeam.outer.partition._region`, clipped to the box) gives its volume.

Per N the table gives the share of the box (and of its feasible part) at that horizon, the
points, the distinct active sets seen (a lower bound of the regions), singletons ``f1`` and
doubletons ``f2``, the Good-Turing sample coverage ``1 - f1/n`` (the share of D_N's sampled
measure in regions already seen), the bias-corrected Chao1 estimate
``S + f1 (f1 - 1) / (2 (f2 + 1))`` (a lower-bound estimator for unequal detection
probabilities; with coverage near 0 it says only "far more than seen"), and a
Horvitz-Thompson estimate ``sum_j 1 / (v_j q(x_j))`` with :math:`q` the pooled sampling
density and :math:`v_j` the volume of the point's critical region in D_N. For uniform
sampling of D_N, :math:`E[1/v] = K / |D_N|`, so the estimate is unbiased, but its terms are
heavy-tailed (a point in a tiny region counts for many), so a single run is usually low and
now and then far high: the table also gives the median of 10 group means, and the total
without its largest terms. The volume in D_N is the region's volume in the box (Qhull on
its vertices in the normalised parameter) times its share outside F_{N-1}, measured with
``--inner`` hit-and-run points of the region, each tested by the horizon-(N-1) QP (at least
half a point's share; "HT box" uses the whole volume in the box, biased low). Points whose
region the builder does not store (thinner than its 1e-7, degenerate) are counted apart.
``--law LAW`` compares with a complete law of the same box (its regions per N, and how many
have a measured part in D_N); ``--records`` reprints the table of an earlier ``--json``.

The demo move (0 -> 0.4 -> 0, ``simulate``'s default square wave: two legs of 15 s) and
``--moves`` rig-campaign moves (``configs/campaigns/rig.toml``'s start and target, seed 3,
its 1.5 s runs) give the share of the replanning periods per N: the reference follows its
plan, so the parameter of period k of a move is the plan's state k on the law's grid (T),
one step shorter each period (checked with the relaxed planner along the demo move).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _layers(relaxed):
    from flexbeam.outer.mpqp import _parametric_rows, unit_terminal_rows

    cache = {}

    def get(N):
        if N not in cache:
            G, w, S, E, F, _, _ = _parametric_rows(relaxed, N)
            cache[N] = (G, w, S) + unit_terminal_rows(E, F)
        return cache[N]
    return get


def draw(lower, upper, points, share, strata, rng):
    """Seeded points: ``(theta, stratum)`` with stratum -1 for the uniform part; and the
    pooled density (relative to uniform) per stratum."""
    from flexbeam.outer.law import BASE_INDEX

    n_s = int(round(share * points)) if strata > 0 else 0
    n_u = points - n_s
    th = [rng.uniform(lower, upper, (n_u, len(lower)))]
    st = [np.full(n_u, -1)]
    s = float(upper[BASE_INDEX])
    edges = s * 2.0 ** -np.arange(strata + 1)[::-1]     # s 2^-strata .. s
    edges[0] = 0.0
    widths = np.diff(edges) / s                          # share of |theta_pb| range
    per = np.full(strata, n_s // strata) if strata else np.zeros(0, int)
    per[:n_s - per.sum()] += 1
    for k in range(strata):
        t = rng.uniform(lower, upper, (per[k], len(lower)))
        mag = rng.uniform(edges[k], edges[k + 1], per[k])
        t[:, BASE_INDEX] = np.where(rng.random(per[k]) < 0.5, -mag, mag)
        th.append(t)
        st.append(np.full(per[k], k))
    # pooled density / uniform density (points per unit of box share), per stratum
    dens = n_u + (per / np.maximum(widths, 1e-300) if strata else np.zeros(0))
    return np.vstack(th), np.concatenate(st), edges, dens, n_u


def calibrate(path, rows, mid, half, in_previous, rng, box_vol, table):
    """Per N, the law's regions against the estimates: how many have a measurable part
    in D_N (``--inner`` hit-and-run points, at least one outside F_{N-1}), and the sum of
    their volumes in D_N against the sampled share of the box."""
    from scipy.spatial import ConvexHull, QhullError

    from flexbeam.outer.law import ExplicitLaw
    from flexbeam.outer.partition import _region

    law = ExplicitLaw.load(path)
    per = defaultdict(list)
    for r in law.regions:
        N = r.horizon
        G, w, S, E, F = rows(N)
        res, why = _region(G, w, S, E, F, list(r.active), mid, half)
        if res is None:
            per[N].append((None, None))
            continue
        try:
            v = float(ConvexHull(res[3]).volume)
        except QhullError:
            v = float(ConvexHull(res[3], qhull_options="QJ").volume)
        share = in_previous(res[1], res[2], res[3], N - 1, rng) if N > 1 else 0.0
        per[N].append((v, share))
    est = {row["N"]: row for row in table}
    print(f"law {path}: {len(law.regions)} regions")
    print(f"{'N':>3} {'law':>5} {'in D_N':>6} {'sum v_D/box':>11} {'sampled':>8} "
          f"{'seen':>5} {'chao1':>7} {'HT':>7}")
    out = {}
    for N in sorted(per):
        vs = [(v, s) for v, s in per[N] if v is not None]
        inside = sum(1 for v, s in vs if s < 1.0)
        vol_d = sum(v * (1.0 - s) for v, s in vs) / box_vol
        e = est.get(N, {})
        out[N] = {"regions": len(per[N]), "with_part_in_D_N": inside, "volume_D_N": vol_d}
        print(f"{N:>3} {len(per[N]):>5} {inside:>6} {vol_d:>11.4f} "
              f"{e.get('share_box', 0.0):>8.4f} {e.get('distinct', 0):>5} "
              f"{e.get('chao1', 0.0):>7.0f} {e.get('ht', 0.0):>7.0f}")
    return out


def main() -> int:
    from scipy.spatial import ConvexHull, QhullError

    from flexbeam.config import load_config
    from flexbeam.outer.law import BASE_INDEX
    from flexbeam.outer.mpqp import parameter_box, relaxed_planner
    from flexbeam.outer.partition import _qp, _region
    from flexbeam.outer.setup import planner_for

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "hiwin.toml"))
    ap.add_argument("--points", type=int, default=4000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--box-scale", type=float, default=1.0)
    ap.add_argument("--strata", type=int, default=8)
    ap.add_argument("--stratified-share", type=float, default=0.5)
    ap.add_argument("--moves", type=int, default=300, help="rig-campaign moves (0: none)")
    ap.add_argument("--inner", type=int, default=32,
                    help="points per sampled region to measure its share in F_{N-1} (0: none)")
    ap.add_argument("--law", default=None,
                    help="a complete law of the same box: compare its regions per N")
    ap.add_argument("--records", default=None,
                    help="reuse the points of an earlier --json output (same options)")
    ap.add_argument("--json", default=None, help="write the per-point records and the table")
    args = ap.parse_args()
    if args.points < 1 or not 0 < args.box_scale <= 1 or args.strata < 0 \
            or not 0 <= args.stratified_share <= 1:
        raise SystemExit("--points >= 1, --box-scale in (0, 1], --strata >= 0, "
                         "--stratified-share in [0, 1]")
    cfg = load_config(args.config)
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    relaxed = relaxed_planner(planner)
    lower, upper = parameter_box(planner)
    lower, upper = args.box_scale * lower, args.box_scale * upper
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    rows = _layers(relaxed)
    rng = np.random.default_rng(np.random.SeedSequence([args.seed, 0xC0047]))
    thetas, strat, edges, dens, n_u = draw(lower, upper, args.points,
                                           args.stratified_share, args.strata, rng)

    box_A = np.vstack([np.eye(len(lower)), -np.eye(len(lower))])

    def in_previous(Az, bz, vz, M, rng):
        """The share of the region (``Az z <= bz`` in the box, vertices ``vz``) inside
        F_M: ``--inner`` hit-and-run points (every 4th step from the vertices' mean), each
        tested by the horizon-M QP."""
        A = np.vstack([Az, box_A])
        b = np.r_[bz, np.ones(len(box_A))]
        z = vz.mean(axis=0)
        G, w, S, E, F = rows(M)
        hits = 0
        for i in range(4 * args.inner):
            d = rng.standard_normal(len(z))
            d /= np.linalg.norm(d)
            ad, slack = A @ d, b - A @ z
            with np.errstate(divide="ignore"):
                t = slack / ad
            hi = np.min(t[ad > 1e-15], initial=np.inf)
            lo = np.max(t[ad < -1e-15], initial=-np.inf)
            z = z + rng.uniform(lo, hi) * d
            if i % 4 == 3:
                th = mid + half * z
                hits += _qp(G, w + S @ th, E, F @ th)[0] == "feasible"
        return hits / args.inner

    def density(theta):          # pooled sampling density relative to uniform (per point)
        if args.strata == 0:
            return float(n_u)
        m = abs(theta[BASE_INDEX])
        k = int(np.clip(np.searchsorted(edges, m, side="right") - 1, 0, args.strata - 1))
        return float(dens[k])

    t0 = time.perf_counter()
    recs = []
    if args.records:             # the points of an earlier run (its --json): table only
        old = json.loads(Path(args.records).read_text())
        recs, thetas, strat = old["records"], (), ()
    for theta, k in zip(thetas, strat):
        relaxed.reset()
        u = relaxed.minimum_time(theta, 0.0)
        q = density(theta)
        if u is None:
            recs.append({"N": None, "stratum": int(k), "q": q})
            continue
        N = len(u)
        G, w, S, E, F = rows(N)
        status, active = _qp(G, w + S @ theta, E, F @ theta)
        rec = {"N": N, "stratum": int(k), "q": q, "active": None, "volume": None,
               "why": status}
        if status == "feasible":
            res, why = _region(G, w, S, E, F, list(active), mid, half)
            rec["active"] = list(active)
            rec["why"] = why
            if res is not None:
                try:
                    rec["volume"] = float(ConvexHull(res[3]).volume)
                except QhullError:      # nearly degenerate vertex set: joggled hull
                    rec["volume"] = float(ConvexHull(res[3], qhull_options="QJ").volume)
                if args.inner and N > 1:
                    rec["in_previous"] = in_previous(res[1], res[2], res[3], N - 1, rng)
        recs.append(rec)
    solve_s = old["solve_s"] if args.records else time.perf_counter() - t0

    # ------------------------------------------------------------------ per-N table
    box_vol = 2.0 ** len(lower)             # the box in z
    total_w = sum(1.0 / r["q"] for r in recs)        # = points / density ... ~ 1 (box share)
    by_n = defaultdict(list)
    for r in recs:
        by_n[r["N"]].append(r)
    feas_share = sum(1.0 / r["q"] for r in recs if r["N"] is not None) / total_w
    table = []
    all_terms = []
    for N in sorted(n for n in by_n if n is not None):
        rs = by_n[N]
        share = sum(1.0 / r["q"] for r in rs) / total_w
        stored = [r for r in rs if r["volume"] is not None]
        keys = Counter(tuple(r["active"]) for r in stored)
        S_obs = len(keys)
        f1 = sum(1 for c in keys.values() if c == 1)
        f2 = sum(1 for c in keys.values() if c == 2)
        n = len(stored)
        chao1 = S_obs + f1 * (f1 - 1) / (2.0 * (f2 + 1))
        # Horvitz-Thompson: K = sum 1/(v q) in units where the box has weight total_w
        # (every point a term, 0 off this N; the standard error treats the points as iid
        # draws of the pooled design, which the stratified part is not exactly)
        def ht_of(vol):
            t = np.array([1.0 / (vol(r) / box_vol * r["q"])
                          if r["N"] == N and r.get("volume") is not None else 0.0
                          for r in recs]) / total_w
            return float(t.sum()), float(np.sqrt(len(t)) * t.std(ddof=1)), t

        ht_box, ht_box_se, _ = ht_of(lambda r: r["volume"])
        # the region's volume in D_N: its share outside F_{N-1}, at least half a test point
        floor = 0.5 / max(args.inner, 1)
        ht, ht_se, terms = ht_of(lambda r: r["volume"]
                                 * max(1.0 - r.get("in_previous", 0.0), floor))
        all_terms.append(terms)
        # median of means (10 seeded groups of the points): less swayed by the few tiny
        # regions that dominate the sum
        groups = np.array_split(np.random.default_rng(7).permutation(len(terms)), 10)
        ht_mom = float(np.median([10.0 * terms[g].sum() for g in groups]))
        table.append({"N": N, "points": len(rs), "points_stored": n,
                      "share_box": share, "share_feasible": share / feas_share,
                      "not_stored": len(rs) - n,
                      "distinct": S_obs, "f1": f1, "f2": f2,
                      "coverage": 1.0 - f1 / n if n else 0.0,
                      "chao1": chao1, "ht": ht, "ht_se": ht_se, "ht_mom": ht_mom, "ht_box_volume": ht_box,
                      "ht_box_volume_se": ht_box_se,
                      "median_volume_z": float(np.median([r["volume"] for r in stored]))
                      if n else None})

    # ------------------------------------------------------------------ moves
    g = planner.grid
    e_pb = np.eye(g.n)[BASE_INDEX]

    def move_horizons(a, b):
        """The law's (relaxed) minimum horizon of the move from rest at ``a`` to ``b``."""
        relaxed.reset()
        uu = relaxed.minimum_time(g.rest_state(a) - b * e_pb, 0.0)
        return None if uu is None else len(uu)

    n1 = move_horizons(0.0, 0.4)
    relaxed.reset()
    plan_u = relaxed.minimum_time(g.rest_state(0.0) - 0.4 * e_pb, 0.0)
    check = []
    for x in g.simulate(g.rest_state(0.0) - 0.4 * e_pb, plan_u)[:-1]:
        relaxed.reset()
        uu = relaxed.minimum_time(x, 0.0)
        check.append(None if uu is None else len(uu))
    demo = {"horizon_0_to_0.4": n1, "horizon_0.4_to_0": move_horizons(0.4, 0.0),
            "relaxed_horizons_along_plan": check,
            "tail_is_one_step_shorter": check == list(range(n1, 0, -1))}
    moves = []
    if args.moves:
        from flexbeam.campaign.spec import load_spec, sample_case

        spec = load_spec(ROOT / "configs" / "campaigns" / "rig.toml")
        for cid in range(args.moves):
            case = sample_case(spec, 3, cid, cfg.modes)
            moves.append((case.start, case.target, move_horizons(case.start, case.target)))
        duration = spec.duration
    T = cfg.outer.period

    def periods_share(horizons, duration):
        """Per N, the share of the moving periods (N >= 1) and, under key 0, the share of
        all periods at rest: a move of horizon N0 from rest has its periods at N0, N0 - 1,
        ..., 1, then rests (N = 0) until ``duration`` (s) ends."""
        per = Counter()
        total = 0
        for N0 in horizons:
            count = int(round(duration / T))
            for k in range(count):
                per[max(N0 - k, 0)] += 1
            total += count
        moving = total - per[0]
        out = {int(N): c / moving for N, c in sorted(per.items()) if N > 0}
        out[0] = per[0] / total
        return out

    # the simulate default: square:0,0.4@15 for 30 s, i.e. two legs of 15 s
    demo["periods_share"] = periods_share([n1, demo["horizon_0.4_to_0"]], 15.0)
    out = {"config": args.config, "box_scale": args.box_scale, "points": args.points,
           "seed": args.seed, "strata": args.strata,
           "stratified_share": args.stratified_share, "solve_s": solve_s,
           "feasible_share_of_box": feas_share,
           "infeasible_points": len(by_n.get(None, [])), "table": table, "demo": demo,
           "rig_moves": len(moves), "rig_duration_s": duration if moves else None,
           "rig_moves_infeasible": sum(m[2] is None for m in moves),
           "rig_periods_share": periods_share([m[2] for m in moves if m[2] is not None],
                                              duration) if moves else None}
    hdr = (f"{'N':>3} {'pts':>5} {'box%':>7} {'feas%':>7} {'seen':>5} {'f1':>5} {'f2':>4} "
           f"{'cover':>6} {'chao1':>9} {'HT box':>9} {'HT':>10} {'HT se':>9} {'HT MoM':>9} "
           f"{'thin':>4} "
           f"{'demo%':>6} {'rig%':>6}  (demo, rig: share of the moving periods)")
    print(f"{args.config}, box x{args.box_scale}, {args.points} points (seed {args.seed}, "
          f"{args.strata} strata, {args.stratified_share:.0%} stratified), "
          f"{solve_s:.0f} s; feasible share of the box {feas_share:.3f}")
    print(hdr)
    rig = out["rig_periods_share"] or {}
    for row in table:
        N = row["N"]
        print(f"{N:>3} {row['points']:>5} {100 * row['share_box']:>7.3f} "
              f"{100 * row['share_feasible']:>7.3f} {row['distinct']:>5} {row['f1']:>5} "
              f"{row['f2']:>4} {row['coverage']:>6.3f} {row['chao1']:>9.0f} "
              f"{row['ht_box_volume']:>9.3g} {row['ht']:>10.3g} {row['ht_se']:>9.2g} "
              f"{row['ht_mom']:>9.3g} {row['not_stored']:>4} "
              f"{100 * demo['periods_share'].get(N, 0):>6.2f} {100 * rig.get(N, 0):>6.2f}")
    print(f"sum: seen {sum(r['distinct'] for r in table)}, chao1 "
          f"{sum(r['chao1'] for r in table):.0f}, HT with the box volume "
          f"{sum(r['ht_box_volume'] for r in table):.3g}, HT {sum(r['ht'] for r in table):.3g}")
    tot = np.sum(all_terms, axis=0) if all_terms else np.zeros(1)
    top = np.sort(tot)[::-1]
    groups = np.array_split(np.random.default_rng(7).permutation(len(tot)), 10)
    out["ht_total"] = float(tot.sum())
    out["ht_total_mom"] = float(np.median([10.0 * tot[g].sum() for g in groups]))
    out["ht_total_without_top"] = {k: float(tot.sum() - top[:k].sum()) for k in (1, 10, 100)}
    print(f"HT total {out['ht_total']:.3g}: median of 10 group means "
          f"{out['ht_total_mom']:.3g}; without the largest 1, 10, 100 terms "
          + ", ".join(f"{v:.3g}" for v in out["ht_total_without_top"].values()))
    print(f"demo: {demo['horizon_0_to_0.4']} and {demo['horizon_0.4_to_0']} steps; at rest "
          f"{100 * demo['periods_share'].get(0, 0):.1f} % of periods; rig: {len(moves)} "
          f"moves, at rest {100 * rig.get(0, 0):.1f} % of periods; along the demo plan the "
          f"minimum horizon falls by one a period: {demo['tail_is_one_step_shorter']}")
    if args.law:
        out["law"] = calibrate(args.law, rows, mid, half, in_previous, rng, box_vol, table)
    if args.json:
        out["records"] = recs
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
