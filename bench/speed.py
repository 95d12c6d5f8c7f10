"""Speed of the simulator (issue 16): one table per goal, each with a baseline measured in the same run.

    python bench/speed.py [--cases 2000] [--skip-closed-loop] [--skip-cli] [--skip-campaign]
                          [--only {kernels,replans,search,figures,cli,default,equal-safety,
                                   startup,campaign}]

Tables: the 30 s two-rate C1 run through the Python API (against the C fast loop alone on the
same reference, the floor); the fast loop's fixed-size kernels against its generic bodies (the
same sources built twice in this run); the baselines C2, C3, C4 on their C loops (against the same law
in Python stepping the same C plant); the replans of a run (wall and CPU time), with its
targets known and not known in advance; the cold
horizon search of campaign moves (from the reach table against the search decided by the QPs alone); the
comparison figures (as written against one by one, in one process); the fastest-tuning
search of compare (its chained target per sample against on the whole array); the CLI
commands (against a bare ``import numpy, scipy.linalg``), and ``compare`` of both configs as
on ``COMPARE_BASE`` against now (session 14, alternated, files compared); the default config (hiwin.toml: the
Youla filter's dense product, block step and band step, the time series writer, its commands
and campaign); a campaign (session 17: the rig campaigns as on ``CAMPAIGN_BASE`` against now,
alternated, their tables compared, and a case's stages by CPU time; the peak resident memory
the run measured, parent and workers, at two sizes, for the per-case slope;
``bench/memory.py`` for 10^5 cases); the start-up of
``simulate`` and ``compare`` (session 13: the code of ``STARTUP_BASE`` against now, outputs
compared). Times are the best of a
few repetitions (the machine is shared); ratios are within this run.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "hiwin-switching.toml"
#: The certified default (N44): the LQG law on the 3-mode filter with a 111-state Youla filter.
DEFAULT = ROOT / "configs" / "hiwin.toml"


def best(fn, repeat: int = 3) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def table(title: str, head: tuple[str, ...], rows: list[tuple]) -> None:
    w = max(len(r[0]) for r in rows)
    print(f"\n{title}")
    print(f"{'':<{w}}  " + "  ".join(f"{h:>12}" for h in head))
    for r in rows:
        print(f"{r[0]:<{w}}  " + "  ".join(f"{v:12.4g}" if isinstance(v, float) else f"{v:>12}"
                                           for v in r[1:]))


def closed_loop() -> None:
    from flexbeam import load_config, runtime
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.setup import planner_for
    from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1
    from flexbeam.simulation.closed_loop import fast_loop_setup

    cfg = load_config(CONFIG)
    design = design_inner(cfg)
    planner, _ = planner_for(cfg, design=design)
    target = parse_target("square:0,0.4@15")
    none = parse_disturbance("none", cfg.disturbance_bound)
    kw = dict(duration=30.0, target=target, disturbance=none, design=design)
    r = simulate_c1(cfg, planner=planner, **kw)
    _, lkw = fast_loop_setup(cfg, design, none)
    periods = len(r.x_ref)
    ps = len(r.t) // periods

    def floor():
        runtime.FastLoop(**lkw).run_periods(r.x_ref, r.log["u_r"], np.zeros(len(r.t)))

    def per_period():             # the loop as it was: one C call per period
        loop = runtime.FastLoop(**lkw)
        log = np.empty((len(r.t), 9))
        for k in range(periods):
            sl = slice(k * ps, (k + 1) * ps)
            loop.set_reference(r.x_ref[k])
            loop.run(r.log["u_r"][sl], np.zeros(ps), log[sl])

    t_floor = best(floor, 5)
    rows = [("C fast loop alone, whole run in one C call (floor)", t_floor)]
    rows.append(("C fast loop, one C call per period", best(per_period, 3)))
    rows.append(("simulate_c1, design and planner given (as a campaign)",
                 best(lambda: simulate_c1(cfg, planner=planner, **kw), 3)))
    import os

    os.environ["FLEXBEAM_CACHE"] = "off"
    rows.append(("simulate_c1, as a campaign, no persistent cache (plans solved)",
                 best(lambda: simulate_c1(cfg, planner=planner, **kw), 3)))
    del os.environ["FLEXBEAM_CACHE"]
    rows.append(("simulate_c1, design given, planner built in the call",
                 best(lambda: simulate_c1(cfg, **kw), 2)))
    rows.append(("simulate_c1, C pieces per sample from Python (engine='python')",
                 best(lambda: simulate_c1(cfg, planner=planner, engine="python", **kw), 1)))
    table("C1, 30 s square wave 0 <-> 0.4 m (goal: >= 2000x real time through the API)",
          ("wall (s)", "x real time", "x floor", "ns/step"),
          [(n, t, 30.0 / t, t / t_floor, t / len(r.t) * 1e9) for n, t in rows])

    from flexbeam.baselines import BASELINES
    from flexbeam.simulation.run import simulate_baseline

    rows = []
    for name in ("c2", "c3", "c4"):
        c = best(lambda: simulate_baseline(cfg, BASELINES[name](), engine="c", **kw), 2)
        py = best(lambda: simulate_baseline(cfg, BASELINES[name](), engine="python", **kw), 1)
        rows.append((f"{name}: C loop", c, py, py / c))
    table("Baselines, 30 s (the law in Python on the same C plant is the baseline)",
          ("C (s)", "Python (s)", "x faster"), rows)

    rows = []
    import os

    from flexbeam.outer.plan_cache import PlanCache
    from flexbeam.outer.replanner import Replanner

    os.environ["FLEXBEAM_CACHE"] = "off"    # the plans solved before the run, not read back
    T = cfg.outer.period
    known = np.array([target(k * T) for k in range(1, 3000)])
    for name, cache, ahead in (("plan_cache=False", False, None),
                               ("plan_cache=True", True, None),
                               ("known targets (prepare ahead)", False, known)):
        for _ in range(2):        # the second run: warm planner caches
            lat, cpu = [], []
            planner.reset()
            rp = Replanner(planner, cfg.outer.period, cache=PlanCache(planner, symmetric=cache))
            rp.start(planner.grid.rest_state(0.0), 0.4)
            rp.prepare(0.4, (0.0, 0.4) if cache else (), ahead=ahead)
            for k in range(1, 3000):
                tgt = target(k * cfg.outer.period)
                c0, w0 = time.thread_time(), time.perf_counter()
                rp.advance(tgt)
                cpu.append(time.thread_time() - c0)
                lat.append(time.perf_counter() - w0)
        lat, cpu = np.array(lat) * 1e3, np.array(cpu) * 1e3
        moves = [k for k in range(len(lat)) if abs(target((k + 1) * cfg.outer.period)
                                                   - target(k * cfg.outer.period)) > 0]
        rows.append((f"{name}: before the run", rp.prepare_time_s * 1e3, "", ""))
        rows.append((f"{name}: period 1 (first move)", lat[0], cpu[0], ""))
        rows.append((f"{name}: target changes, max", lat[moves].max(),
                     cpu[moves].max(), ""))
        rows.append((f"{name}: every period, max", lat.max(), cpu.max(),
                     float(np.percentile(lat, 99))))
    del os.environ["FLEXBEAM_CACHE"]
    table("Replans of a 60 s square wave (ms; goal: every replan <= 5 ms)",
          ("wall", "CPU", "wall p99"), rows)


def replans_unknown(targets: int = 40, seed: int = 0, configs=(CONFIG, DEFAULT)) -> None:
    """Replans of a run whose targets are not known in advance: a fresh planner (this
    process's first solve included), the target a plain function (no ``samples``, so nothing
    is prepared), a new uniform random target in X' every ``dwell`` s: 1 s (every move from
    rest) and 0.2 s (most moves cut short: the replan starts mid-move). Each period's wall
    and CPU time and the QPs it solved, with the reach table (N47) and without it (the
    baseline: the search decided by the QPs alone), with and without session 15's row pool
    of a search (the rows of a search's earlier solves seed its later ones) and warm rounds
    (each round of row generation starts from the last one's active set), and with session
    17's horizon table (a replan mid-move begins its search at the table's guess; the table
    made once here, its time reported), and with session 18's certificates in it (the
    search begins above the largest horizon they prove infeasible; that table made here
    too), and session 18's with DAQP built for this CPU (session 19: ``build/daqp-native``,
    which ``make bench`` makes; loaded beside the installed wheel), the six in this process,
    side by side: each period is run by every variant in turn, the order rotating, so that
    a slow minute of the shared machine falls on all of them. The plans of session 15's runs
    are compared with those of session 14's, session 17's with session 15's, session 18's
    with session 17's and session 19's with session 18's (statuses equal, the largest
    difference of u_r). For the switching config and the default."""
    import os

    from flexbeam import load_config

    os.environ["FLEXBEAM_CACHE"] = "off"
    for path in configs:
        _replans_of(load_config(path), path.name, targets, seed)
    del os.environ["FLEXBEAM_CACHE"]


def _replans_of(cfg, name_of_config: str, targets: int, seed: int) -> None:
    """:func:`replans_unknown` for one configuration."""
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.horizon_table import HORIZON_TABLE_SAMPLES, build_horizon_table
    from flexbeam.outer.replanner import Replanner
    from flexbeam.outer.setup import planner_for

    design = design_inner(cfg)
    T = cfg.outer.period
    builder, _ = planner_for(cfg, design=design)
    made = {}
    for certs in (False, True):
        c0, w0 = time.process_time(), time.perf_counter()
        made[certs] = build_horizon_table(builder, HORIZON_TABLE_SAMPLES, certificates=certs)
        made[certs, "s"] = (time.perf_counter() - w0, time.process_time() - c0)
    htable0, htable = made[False], made[True]
    from flexbeam.solver_builds import load_daqp, using_daqp

    import daqp as wheel
    try:
        native = load_daqp(ROOT / "build" / "daqp-native")
    except FileNotFoundError as exc:
        print(f"\n(no DAQP built for this CPU, so no session-19 row: {exc})")
        native = None
    for dwell in (1.0, 0.2):
        rows, segs, runs = [], {}, []
        for name, reach, pool, guesses, module in (
                ("QPs alone (before)", False, False, None, wheel),
                ("reach table (session 14)", True, False, None, wheel),
                ("reach table, row pool, warm rounds", True, True, None, wheel),
                (f"the same, horizon table of {len(htable)} (session 17)", True, True, htable0,
                 wheel),
                ("the same, with its certificates (session 18)", True, True, htable, wheel),
                ("the same, DAQP built for this CPU (session 19)", True, True, htable, native)):
            if module is None:
                continue
            planner, _ = planner_for(cfg, design=design)
            planner.row_pool = planner.warm_rounds = pool
            planner.horizon_table = guesses
            g = planner.grid
            if not reach:
                planner._reach = np.zeros(1)     # no start, no proof: the QPs decide
            per = int(round(dwell / T))
            goals = np.random.default_rng(seed).uniform(g.lower[2], g.upper[2], targets)
            rp = Replanner(planner, T)
            with using_daqp(module):
                rp.start(g.rest_state(0.0), float(goals[0]))
            key = (reach, pool, None if guesses is None else guesses.certificates is not None,
                   module is native)
            runs.append((name, key, planner, rp, module, [], [], [], []))
        # the variants side by side, one period each in turn (the order rotating), so that a
        # slow minute of the shared machine falls on all of them
        for k in range(1, targets * per):
            tgt = float(goals[k // per])
            turn = k % len(runs)
            for name, key, planner, rp, module, lat, cpu, qps, seg in runs[turn:] + runs[:turn]:
                with using_daqp(module):
                    s0, c0, w0 = planner.solves, time.thread_time(), time.perf_counter()
                    sg = rp.advance(tgt)
                    cpu.append(time.thread_time() - c0)
                    lat.append(time.perf_counter() - w0)
                qps.append(planner.solves - s0)
                seg.append((sg.status, sg.u))
        for name, key, planner, rp, module, lat, cpu, qps, seg in runs:
            segs[key] = seg
            lat, cpu, qps = np.array(lat) * 1e3, np.array(cpu) * 1e3, np.array(qps)
            s = np.flatnonzero(qps > 0)
            rows += [(f"{name}: period 1 (the first solve of the process)", lat[0], cpu[0],
                      float(qps[0])),
                     (f"{name}: replans with a search ({len(s)}), median",
                      float(np.median(lat[s])), float(np.median(cpu[s])),
                      float(np.median(qps[s]))),
                     (f"{name}: replans with a search, max", lat[s].max(), cpu[s].max(),
                      float(qps[s].max())),
                     (f"{name}: replans over 5 ms (of {len(s)})", float((lat[s] > 5).sum()),
                      float((cpu[s] > 5).sum()), ""),
                     (f"{name}: every period, max", lat.max(), cpu.max(), "")]
        for certs, what in ((False, "without certificates"), (True, "with certificates")):
            rows.append((f"horizon table of {len(htable)} {what}: made once per grid (s)",
                         made[certs, "s"][0], made[certs, "s"][1], ""))
        notes = []
        for what, old_key, new_key in (("session 15 against session 14", (True, False, None, False),
                                        (True, True, None, False)),
                                       ("session 17 against session 15", (True, True, None, False),
                                        (True, True, False, False)),
                                       ("session 18 against session 17", (True, True, False,
                                                                          False),
                                        (True, True, True, False)),
                                       ("session 19 against session 18", (True, True, True, False),
                                        (True, True, True, True))):
            if old_key not in segs or new_key not in segs:
                continue
            a, b = segs[old_key], segs[new_key]
            same = sum(x[0] == y[0] for x, y in zip(a, b))
            du = max(float(np.max(np.abs(x[1] - y[1]), initial=0.0)) for x, y in zip(a, b))
            notes.append(f"{what}: {same}/{len(a)} segments of the same status, max |du_r| "
                         f"{du:.2g} V")
        table(f"Replans of {name_of_config}, {targets} random targets not known in advance, "
              f"{dwell:g} s apart "
              f"(ms; goal: every replan <= 5 ms; {'; '.join(notes)})", ("wall", "CPU", "QPs"),
              rows)


def planner_search(moves: int = 400) -> None:
    """The cold horizon search of campaign cases (rest at a random start to a random target):
    the search without the reach table (bisection decided by the QPs alone, the baseline),
    the same with the row pool and warm rounds of session 15, and the search from the reach
    table (N47) with the solves of session 14 and of session 15 (one QP a move: the cost of
    a campaign case's plan), same moves, same process, alternated per move; CPU time of this
    thread (the machine is shared). The plans are compared (horizons equal, the largest
    difference of u_r, how many bit for bit) between the reach table and the QPs alone."""
    from flexbeam import load_config
    from flexbeam.campaign.spec import load_spec, sample_case
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.setup import planner_for

    cfg = load_config(CONFIG)
    design = design_inner(cfg)
    fast, _ = planner_for(cfg, design=design)
    full, _ = planner_for(cfg, design=design)
    bare, _ = planner_for(cfg, design=design)
    t0 = time.perf_counter()
    fast.rest_reach()
    t_reach = time.perf_counter() - t0
    full._reach = np.zeros(1)                       # no start, no proof: the QPs decide
    bare._reach = np.zeros(1)
    bare.row_pool = bare.warm_rounds = False        # and each solve as in session 14
    fast14, _ = planner_for(cfg, design=design)     # the reach table, solves as in session 14
    fast14._reach = fast.rest_reach()
    fast14.row_pool = fast14.warm_rounds = False
    fast.load_fallback()         # a move DAQP cannot decide: HiGHS, without its import
    spec = load_spec(ROOT / "configs" / "campaigns" / "rig.toml")
    g = fast.grid
    names = {"bare": "QPs alone, no row pool (session 14)", "full": "QPs alone, row pool, warm rounds",
             "reach14": "reach table, solves as in session 14", "reach": "reach table (session 15)"}
    stats = {k: [0.0, 0, 0.0] for k in names}       # time, QPs, max ms
    same, steps_same, du = 0, 0, 0.0
    for cid in range(moves):
        c = sample_case(spec, 3, cid, 3)
        x0 = g.rest_state(c.start)
        plans = {}
        for key, pl in (("reach", fast), ("full", full), ("reach14", fast14), ("bare", bare)):
            pl.reset()
            t0 = time.thread_time()
            plans[key] = pl.solve(x0, c.target)
            dt = time.thread_time() - t0
            stats[key][0] += dt
            stats[key][1] += plans[key].solves
            stats[key][2] = max(stats[key][2], dt * 1e3)
        p, q = plans["reach"], plans["bare"]
        same += p.u.tobytes() == q.u.tobytes()
        steps_same += p.steps == q.steps == plans["full"].steps
        if p.steps == q.steps:
            du = max(du, float(np.max(np.abs(p.u - q.u), initial=0.0)),
                     float(np.max(np.abs(plans["full"].u - q.u), initial=0.0)))
    rows = [(f"{names[k]}: {moves} moves", v[0] / moves * 1e3, v[2], v[1] / moves,
             stats["bare"][0] / v[0]) for k, v in stats.items()]
    rows.append(("the reach table itself (once per grid, before the run; wall)", t_reach * 1e3,
                 "", "", ""))
    table(f"Cold horizon search of campaign moves ({steps_same}/{moves} horizons equal, "
          f"{same} plans bit for bit, max |du_r| {du:.2g} V; CPU)",
          ("ms/move", "max ms/move", "QPs/move", "x bare"), rows)


def figures() -> None:
    """The comparison figures of a 30 s run as written (traces thinned to min/max envelopes
    at the PNG's resolution, the layout solved once per figure, "best" legends pinned),
    against the same figures with the whole traces and the layout and legends solved again
    for each format (how they were written before), in this process."""
    import tempfile
    from unittest import mock

    from flexbeam import load_config
    from flexbeam.analysis import figures as F
    from flexbeam.analysis.compare import compare
    from flexbeam.simulation import parse_disturbance, parse_target

    cfg = load_config(CONFIG)
    r = compare(cfg, duration=30.0, target=parse_target("square:0,0.4@15"),
                disturbance=parse_disturbance("none", cfg.disturbance_bound)).results
    F._pyplot()

    def before(fig, out, stem):
        return [F._write_figure(fig, out / f"{stem}.{ext}", dpi=F.DPI) for ext in ("png", "svg")]

    def session12(fig, out, stem):
        """_save as written in session 12: the layout solved in the PNG's first draw (savefig
        draws each file twice when the figure has a layout engine, a placeholder included)."""
        paths = []
        for ext in ("png", "svg"):
            paths.append(out / f"{stem}.{ext}")
            F._write_figure(fig, paths[-1], dpi=F.DPI)
            fig.set_layout_engine("none")
            F._freeze_legends(fig)
        return paths

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        now, one, two, zlib6, s12 = [], [], [], [], []
        idle = F._idle_cores()
        for _ in range(3):                # alternated: the machine is shared
            with mock.patch.object(F, "_save", session12):
                s12.append(best(lambda: F.comparison_figures(r, cfg, out / "s12", workers=1),
                                1))
            one.append(best(lambda: F.comparison_figures(r, cfg, out / "one", workers=1), 1))
            with mock.patch.object(F, "_idle_cores", lambda: 2):
                two.append(best(lambda: F.comparison_figures(r, cfg, out / "two", workers=2), 1))
            now.append(best(lambda: F.comparison_figures(r, cfg, out / "now"), 1))
            with mock.patch.object(F, "PNG_COMPRESS_LEVEL", 6):
                zlib6.append(best(lambda: F.comparison_figures(r, cfg, out, workers=1), 1))
        same = all((out / "one" / p.name).read_bytes() == p.read_bytes()
                   == (out / "two" / p.name).read_bytes() == (out / "s12" / p.name).read_bytes()
                   for p in (out / "now").glob("*.png"))
        now, one, two, zlib6, s12 = min(now), min(one), min(two), min(zlib6), min(s12)
        with mock.patch.object(F, "envelope", lambda t, y, columns: (t, y)), \
                mock.patch.object(F, "_save", before), \
                mock.patch.object(F, "PNG_COMPRESS_LEVEL", 6):
            old = best(lambda: F.comparison_figures(r, cfg, out, workers=1), 2)
    table("Comparison figures (4 figures, PNG + SVG each)", ("wall (s)", "x before", "PNGs same"),
          [("whole traces, layout and legends solved per format, zlib 6 (before)", old, 1.0, ""),
           ("as written now but PNG zlib level 6 (Pillow's default, as in session 9)", zlib6,
            old / zlib6, ""),
           ("as written in session 12 (savefig's two draws per file), one process", s12,
            old / s12, ""),
           ("as written in session 13 (the layout solved once, one draw per file), one "
            "process", one, old / one, ""),
           ("the same figures in 2 forked processes, a figure each", two, old / two, ""),
           (f"as written now ({min(F.FIGURE_WORKERS, idle)} process(es): {idle} idle core(s) "
            "at the start)", now, old / now, "yes" if same else "NO")])


def equal_safety() -> None:
    """The fastest-tuning search of ``flexbeam compare`` (ZV, ZVD, Ruckig; 27 runs of the
    chained moves, not cached) with the chained target evaluated per sample (before) and on
    the whole array (``chain_target.samples``, now), alternated; the tunings compared."""
    from unittest import mock

    from flexbeam import load_config
    from flexbeam.baselines import fastest
    from flexbeam.inner.design import design_inner
    from flexbeam.simulation import parse_target

    def per_sample(goals, ends):
        f = chain_target(goals, ends)
        return lambda t: f(t)              # no .samples: target_samples calls it per sample

    chain_target = fastest.chain_target
    rows = []
    for path in (DEFAULT, CONFIG):
        cfg = load_config(path)
        design = design_inner(cfg)
        moves = fastest.moves_of(parse_target("square:0,0.4@15"), 30.0, 1.0 / design.sample_rate)
        got, old, new = {}, [], []

        def search(key):
            got[key] = {k: (v.scale, v.infeasible_scale, v.evaluations) for k, v in
                        fastest.fastest_tunings(cfg, moves, design=design, cache=False).items()}
        for _ in range(2):
            with mock.patch.object(fastest, "chain_target", per_sample):
                old.append(best(lambda: search("old"), 1))
            new.append(best(lambda: search("new"), 1))
        rows += [(f"{path.name}: target per sample (before, baseline)", min(old), 1.0, ""),
                 (f"{path.name}: target on the whole array (now)", min(new), min(old) / min(new),
                  "yes" if got["old"] == got["new"] else "NO")]
    table("Fastest tunings of compare's square wave (ZV, ZVD, Ruckig; not cached)",
          ("wall (s)", "x before", "same tunings"), rows)


def cli() -> None:
    exe = Path(sys.executable).parent / "flexbeam"
    import os

    one = dict(os.environ, OPENBLAS_NUM_THREADS="1")   # what the flexbeam command sets
    runs = [("python -c 'import numpy, scipy.linalg, scipy.optimize' (baseline)",
             [sys.executable, "-c", "import numpy, scipy.linalg, scipy.optimize"]),
            ("python -c 'import numpy, scipy.linalg', OPENBLAS_NUM_THREADS=1",
             [sys.executable, "-c", "import numpy, scipy.linalg"]),
            ("flexbeam simulate --controller c1 --duration 30 (goal <= 0.4 s)",
             [str(exe), "simulate", str(CONFIG), "--controller", "c1", "--duration", "30"]),
            ("flexbeam compare (goal <= 3 s)",
             [str(exe), "compare", str(CONFIG), "--out", str(ROOT / "build" / "bench-compare")]),
            ("flexbeam compare hiwin.toml, the default (goal <= 3 s)",
             [str(exe), "compare", str(DEFAULT), "--out", str(ROOT / "build" / "bench-compare")])]
    rows = []
    base = None
    for name, cmd in runs:
        env = one if "OPENBLAS" in name else None
        t = best(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env),
                 1 if "compare" in name else 3)
        base = base or t
        rows.append((name, t, t / base))
    table("Commands (wall, best of 3; compare once; the persistent cache warm)",
          ("wall (s)", "x baseline"), rows)
    compare_ab()


#: The baseline of :func:`compare_ab`, its Python files over this install's C library. It
#: was 0950708, session 14's branch point (before the figure process and the pinned ticks);
#: those files refuse the runtime's layout of session 15 (14), so since session 19 it is
#: session 17's start, the commit of ``CAMPAIGN_BASE`` below.
COMPARE_BASE = "fec0ebc"


def compare_ab(repeats: int = 3) -> None:
    """Session 14: ``flexbeam compare`` of both configs as on :data:`COMPARE_BASE` (before,
    the baseline) and as now, alternated in the same minutes (best and median wall, median
    CPU of the command and its children); metrics, PNGs and SVGs compared (the SVGs with a
    fixed hash salt and date)."""
    import os
    import resource
    import shutil
    import statistics
    import tempfile

    exe = str(Path(sys.executable).parent / "flexbeam")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rc = tmp / "matplotlibrc"
        rc.write_text("svg.hashsalt: flexbeam-bench\n")
        envs = {"before": dict(os.environ, PYTHONPATH=str(_old_package(tmp / "old",
                                                                         COMPARE_BASE))),
                "now": {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}}
        for e in envs.values():
            e.update(MATPLOTLIBRC=str(rc), SOURCE_DATE_EPOCH="1766000000")
        load = [os.getloadavg()[0]]
        for path in (DEFAULT, CONFIG):
            wall, cpu = {"before": [], "now": []}, {"before": [], "now": []}
            for _ in range(repeats):
                for v in ("before", "now"):
                    out = tmp / f"cmp-{v}"
                    shutil.rmtree(out, ignore_errors=True)
                    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    t0 = time.perf_counter()
                    subprocess.run([exe, "compare", str(path), "--out", str(out)], check=True,
                                   capture_output=True, env=envs[v], cwd=tmp)
                    wall[v].append(time.perf_counter() - t0)
                    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                    cpu[v].append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
            names = sorted(p.name for p in (tmp / "cmp-now").iterdir()
                           if p.suffix in (".png", ".svg") or p.name.startswith("metrics."))
            same = all((tmp / "cmp-before" / n).read_bytes() == (tmp / "cmp-now" / n).read_bytes()
                       for n in names)
            for v in ("before", "now"):
                label = (f"compare {path.name}, {COMPARE_BASE} (before, baseline)" if v == "before"
                         else f"compare {path.name}, now (goal <= 3 s)")
                rows.append((label, min(wall[v]), statistics.median(wall[v]),
                             statistics.median(cpu[v]), min(wall["before"]) / min(wall[v]),
                             ("yes" if same else "NO") + f" ({len(names)})" if v == "now" else ""))
        load.append(os.getloadavg()[0])
    table(f"compare, session 14: {COMPARE_BASE} against now, alternated ({repeats} each; "
          f"load {load[0]:.1f} -> {load[1]:.1f})",
          ("best (s)", "median (s)", "CPU (s)", "x before", "same files"), rows)


#: The baseline of :func:`startup`, its Python files run over this install's C library. It
#: was f3edab9, the commit before session 13's start-up work; session 15 changed the
#: runtime's layout (14), so those files refuse today's library ("runtime layout version 14
#: != binding's 13"): since session 19 the baseline is :data:`CAMPAIGN_BASE`'s commit
#: (session 17's start), the oldest whose Python runs over it.
STARTUP_BASE = "fec0ebc"


def _old_package(tmp: Path, commit: str = STARTUP_BASE) -> Path:
    """``commit``'s ``src/flexbeam`` in ``tmp``, with the installed package's C library and
    sources beside it (the same C), for ``PYTHONPATH``."""
    import io
    import shutil
    import tarfile

    import flexbeam

    data = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src/flexbeam"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(tmp, filter="data")
    pkg = tmp / "src" / "flexbeam"
    installed = Path(flexbeam.__file__).parent
    for f in installed.glob("*.so"):
        shutil.copy2(f, pkg / f.name)
    if (installed / "csrc").is_dir():
        shutil.copytree(installed / "csrc", pkg / "csrc", dirs_exist_ok=True)
    return tmp / "src"


def startup(repeats: int = 5) -> None:
    """Session 13: ``flexbeam simulate`` (no ``--out``) and ``compare`` of both configs, as
    on :data:`STARTUP_BASE` (its Python files over this install's C library) and as now,
    alternated in the same minutes, against a bare ``import numpy``; the outputs compared
    (``simulate --out``'s CSV and JSON; compare's metrics, PNGs and SVGs, the SVGs with a
    fixed hash salt and date; the printed tables but for the times)."""
    import os
    import re
    import shutil
    import tempfile

    exe = str(Path(sys.executable).parent / "flexbeam")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old_path = _old_package(tmp / "old")
        rc = tmp / "matplotlibrc"
        rc.write_text("svg.hashsalt: flexbeam-bench\n")
        envs = {"old": dict(os.environ, PYTHONPATH=str(old_path)),
                "new": {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}}
        for e in envs.values():
            e.update(MATPLOTLIBRC=str(rc), SOURCE_DATE_EPOCH="1766000000")
        # the times a run measures of itself (and session 18's replanner line, all times)
        strip = re.compile(r"\(wall [0-9.]+ s\)|[0-9.]+ s(, cached)?\)|^wrote .*$|^replanner: .*\n",
                           re.M)

        def run(v, cmd):
            r = subprocess.run(cmd, check=True, capture_output=True, text=True, env=envs[v],
                               cwd=tmp)
            return strip.sub("", r.stdout)

        rows, same = [], {}
        t = best(lambda: subprocess.run([sys.executable, "-c", "import numpy"], check=True),
                 repeats)
        rows.append(("python -c 'import numpy' (baseline)", t, 1.0, ""))
        base = t
        for path in (DEFAULT, CONFIG):
            times = {"old": [], "new": []}
            printed = {}
            for _ in range(repeats):
                for v in ("old", "new"):
                    cmd = [exe, "simulate", str(path), "--controller", "c1", "--duration", "30"]
                    t0 = time.perf_counter()
                    printed[v] = run(v, cmd)
                    times[v].append(time.perf_counter() - t0)
            files = {}
            for v in ("old", "new"):
                out = tmp / f"sim-{v}"
                run(v, [exe, "simulate", str(path), "--controller", "c1", "--duration", "30",
                        "--out", str(out)])
                files[v] = [(out / f).read_bytes() for f in ("c1_timeseries.csv",
                                                             "c1_metrics.json")]
            ok = files["old"] == files["new"] and printed["old"] == printed["new"]
            for v in ("old", "new"):
                rows.append((f"simulate {path.name} --controller c1 --duration 30, {v} "
                             "(goal <= 0.4 s)", min(times[v]), min(times[v]) / base,
                             ("yes" if ok else "NO") if v == "new" else ""))
        for path in (DEFAULT, CONFIG):
            times = {"old": [], "new": []}
            outs = {}
            for v in ("old", "new"):          # the tunings searched once per code, not timed
                run(v, [exe, "compare", str(path), "--out", str(tmp / f"warm-{v}")])
            for _ in range(max(2, repeats // 2)):
                for v in ("old", "new"):
                    out = tmp / f"cmp-{v}"
                    shutil.rmtree(out, ignore_errors=True)
                    t0 = time.perf_counter()
                    outs[v] = run(v, [exe, "compare", str(path), "--out", str(out)])
                    times[v].append(time.perf_counter() - t0)
            names = sorted(p.name for p in (tmp / "cmp-new").iterdir()
                           if p.suffix in (".png", ".svg") or p.name.startswith("metrics."))
            ok = outs["old"] == outs["new"] and all(
                (tmp / "cmp-old" / n).read_bytes() == (tmp / "cmp-new" / n).read_bytes()
                for n in names)
            for v in ("old", "new"):
                rows.append((f"compare {path.name}, {v} (goal <= 3 s)", min(times[v]),
                             min(times[v]) / base,
                             (f"yes ({len(names)} files)" if ok else "NO") if v == "new" else ""))
    table(f"Start-up, session 13: {STARTUP_BASE} (old) against now, alternated (best of "
          f"{repeats}, compare of {max(2, repeats // 2)}; the persistent cache warm; load "
          f"{os.getloadavg()[0]:.2f})", ("wall (s)", "x baseline", "same output"), rows)


def _runtime_variants(tmp: str, variants) -> dict:
    """The runtime's sources built once per ``(name, flags)`` of ``variants`` with the same
    ``cc -O3`` command, in CMake's order of the sources, in folder ``tmp``, then the installed
    library: name -> a loaded, declared library."""
    import ctypes
    import os

    from flexbeam import runtime

    src = ROOT / "runtime"
    order = ("propagate", "inner", "locate", "controller", "status", "sim", "layout")  # CMake's
    libs = {}
    for name, flags in variants:
        out = Path(tmp) / f"lib{len(libs)}.so"
        subprocess.run([os.environ.get("CC", "cc"), "-std=c99", "-O3", "-fPIC", "-shared",
                        *flags, "-I", str(src / "include"),
                        *[str(src / "src" / f"{f}.c") for f in order], "-lm", "-o",
                        str(out)], check=True)
        libs[name] = ctypes.CDLL(str(out))
        runtime._declare(libs[name])
    libs["the installed library (pip's CMake build)"] = runtime.load_library()
    return libs


def _time_fast_loops(libs: dict, lkw: dict, r, repeats: int, fewer=None):
    """The fast loop of ``lkw`` on the reference of run ``r`` with each library of ``libs``,
    alternated, ``repeats`` times (a library whose name holds ``fewer[0]``: ``fewer[1]``
    times): ``(logs, times)`` by name, the last log and every wall time (s)."""
    from flexbeam import runtime

    steps = len(r.t)
    logs, times = {}, {name: [] for name in libs}
    z = np.zeros(steps)
    for k in range(repeats):
        for name, lib in libs.items():
            if fewer is not None and k >= fewer[1] and fewer[0] in name:
                continue
            loop = runtime.FastLoop(**lkw)
            if isinstance(lib, tuple):           # (library, a change of the loop's data)
                lib, change = lib
                change(loop)
            loop._lib = lib
            log = np.empty((steps, 9))
            t0 = time.perf_counter()
            loop.run_periods(r.x_ref, r.log["u_r"], z, log)
            times[name].append(time.perf_counter() - t0)
            logs[name] = log
    return logs, times


def _without_bands(loop) -> None:
    """The loop's Youla filter without ``QA_bands`` (a copy of its struct): the block step."""
    import ctypes

    ep = type(loop.estimator).from_buffer_copy(loop.estimator)
    ep._arrays = loop.estimator._arrays
    ep.QA_bands = None
    loop.estimator = ep
    loop._est_refs = (ctypes.byref(ep), loop._est_refs[1])


def kernels() -> None:
    """The C fast loop's fixed-size kernels against the generic bodies, in this process: the
    same sources built twice with the same compiler command, once with
    ``-DFLEXBEAM_GENERIC_KERNELS_ONLY=1`` (the baseline), each driving the same
    :class:`~flexbeam.runtime.FastLoop` on the 30 s C1 run; the logs must be bit-identical."""
    import ctypes
    import os
    import tempfile

    from flexbeam import load_config, runtime
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.setup import planner_for
    from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1
    from flexbeam.simulation.closed_loop import fast_loop_setup

    cfg = load_config(CONFIG)
    design = design_inner(cfg)
    planner, _ = planner_for(cfg, design=design)
    none = parse_disturbance("none", cfg.disturbance_bound)
    r = simulate_c1(cfg, planner=planner, duration=30.0, target=parse_target("square:0,0.4@15"),
                    disturbance=none, design=design)
    _, lkw = fast_loop_setup(cfg, design, none)
    with tempfile.TemporaryDirectory() as tmp:
        libs = _runtime_variants(tmp, (("generic bodies (baseline)",
                                        ["-DFLEXBEAM_GENERIC_KERNELS_ONLY=1"]),
                                       ("fixed-size kernels", [])))
        steps = len(r.t)
        logs, times = _time_fast_loops(libs, lkw, r, repeats=9)     # alternated, best of 9
    ref = next(iter(logs.values()))
    base = min(next(iter(times.values())))
    rows = [(name, min(t) * 1e3, min(t) / steps * 1e9, base / min(t),
             "yes" if logs[name].tobytes() == ref.tobytes() else "NO")
            for name, t in times.items()]
    table("C1 fast loop, 30 s run in one C call: fixed-size kernels against the generic bodies "
          "(same process)", ("wall (ms)", "ns/step", "x generic", "log same"), rows)


def default(cases: int = 200) -> None:
    """The default config (configs/hiwin.toml), session 12: the fast loop with the Youla
    filter's dense product (the generic build, the baseline) against its block step (the
    same sources, built in this run), logs compared; simulate_c1; the time series writer
    row by row (the csv module, as it was) against column by column; the commands; its rig
    campaign on 1 and 2 workers."""
    import ctypes
    import csv
    import io
    import os
    import tempfile

    from flexbeam import load_config, runtime
    from flexbeam.cli import TIMESERIES_KEYS, timeseries_csv_rows
    from flexbeam.inner.design import design_inner
    from flexbeam.outer.setup import planner_for
    from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1
    from flexbeam.simulation.closed_loop import fast_loop_setup

    cfg = load_config(DEFAULT)
    design = design_inner(cfg)
    planner, _ = planner_for(cfg, design=design)
    none = parse_disturbance("none", cfg.disturbance_bound)
    kw = dict(duration=30.0, target=parse_target("square:0,0.4@15"), disturbance=none,
              design=design)
    r = simulate_c1(cfg, planner=planner, **kw)
    _, lkw = fast_loop_setup(cfg, design, none)
    steps = len(r.t)
    with tempfile.TemporaryDirectory() as tmp:
        libs = _runtime_variants(tmp, (("Youla filter as the dense product (baseline)",
                                        ["-DFLEXBEAM_GENERIC_KERNELS_ONLY=1"]),
                                       ("Youla filter on QA's bands, baseline instructions", []),
                                       ("Youla filter on QA's bands, AVX2 clones",
                                        ["-DFLEXBEAM_CLONES"]),
                                       ("bands, AVX2 clones, QC xq with i rising (session 15's "
                                        "order: other bits)",
                                        ["-DFLEXBEAM_CLONES", "-DFLEXBEAM_YOULA_SEQUENTIAL=1"])))
        libs = {**dict(list(libs.items())[:1]),
                "Youla filter by QA's diagonal blocks (no bands)":
                    (libs["Youla filter on QA's bands, baseline instructions"], _without_bands),
                **dict(list(libs.items())[1:])}
        # alternated, best of 5 (the dense: of 2)
        logs, times = _time_fast_loops(libs, lkw, r, repeats=5, fewer=("dense", 2))
    ref = next(iter(logs.values()))
    base = min(next(iter(times.values())))
    # the sequential order has other bits by design: its log is compared with the lanes' in
    # the table below, within the sensor quantum
    rows = [(f"C fast loop alone, {name}", min(t) * 1e3, 30.0 / min(t), min(t) / steps * 1e9,
             base / min(t), "yes" if logs[name].tobytes() == ref.tobytes() else "NO")
            for name, t in times.items()]
    seq = next(logs[n] for n in logs if "i rising" in n)
    lanes = logs["Youla filter on QA's bands, AVX2 clones"]
    cols = runtime.SIM_LOG_FIELDS
    table(f"The Youla output in eight lanes against i rising (session 15), 30 s, max |difference| "
          f"(sensor quantum {cfg.simulation.sensor_resolution:g} m)", ("max |lanes - i rising|",
                                                                       "samples differing"),
          [(c, float(np.max(np.abs(lanes[:, i] - seq[:, i]))), int(np.sum(lanes[:, i] != seq[:, i])))
           for i, c in enumerate(cols)])
    t = best(lambda: simulate_c1(cfg, planner=planner, **kw), 5)
    rows.append(("simulate_c1, design and planner given (as a campaign)", t * 1e3, 30.0 / t,
                 t / steps * 1e9, base / t, ""))
    table("Default config (hiwin.toml: LQG + 111-state Youla filter), C1, 30 s square wave "
          "(same process)", ("wall (ms)", "x real time", "ns/step", "x dense", "log same"), rows)

    def row_by_row():
        f = io.StringIO(newline="")
        w = csv.writer(f)
        w.writerow(["t", *TIMESERIES_KEYS])
        for row in zip(r.t, *[r.log[k] for k in TIMESERIES_KEYS]):
            w.writerow([repr(float(v)) for v in row])
        return f.getvalue()

    texts = {}

    def keep(name, fn):
        def run():
            texts[name] = fn()
        return run

    writers = [("csv.writer, repr per value, row by row (before, baseline)", row_by_row),
               ("column by column (now)", lambda: "".join(timeseries_csv_rows(r.t, r.log)))]
    t_w = {name: best(keep(name, fn), 3) for name, fn in writers}
    b = t_w[writers[0][0]]
    table(f"simulate --out's CSV of the 30 s run ({steps} rows x 12, "
          f"{len(texts[writers[0][0]]) / 1e6:.1f} MB, formatting only)",
          ("wall (s)", "x before", "same text"),
          [(n, t, b / t, "yes" if texts[n] == texts[writers[0][0]] else "NO")
           for n, t in t_w.items()])

    exe = Path(sys.executable).parent / "flexbeam"
    out_dir = ROOT / "build" / "bench-simulate-default"
    runs = [("python -c 'import numpy' (baseline)", [sys.executable, "-c", "import numpy"]),
            ("flexbeam simulate hiwin.toml --controller c1 --duration 30 (goal <= 0.4 s)",
             [str(exe), "simulate", str(DEFAULT), "--controller", "c1", "--duration", "30"]),
            ("the same with --out (the CSV and the metrics written)",
             [str(exe), "simulate", str(DEFAULT), "--controller", "c1", "--duration", "30",
              "--out", str(out_dir)])]
    spec = ROOT / "configs" / "campaigns" / "rig.toml"
    for w in (1, 2):
        runs.append((f"campaign hiwin.toml, rig spec, {cases} cases x c1, {w} worker(s)",
                     [str(exe), "campaign", str(DEFAULT), "--cases", str(cases), "--seed", "3",
                      "--spec", str(spec), "--controllers", "c1", "--workers", str(w),
                      "--force", "--out", str(ROOT / "build" / f"bench-campaign-default-{w}")]))
    rows = []
    base = None
    for name, cmd in runs:
        t = best(lambda: subprocess.run(cmd, check=True, capture_output=True),
                 1 if "campaign" in name else 3)
        base = base or t
        rows.append((name, t, t / base, f"{cases / t:.1f}" if "campaign" in name else ""))
    same = ((ROOT / "build" / "bench-campaign-default-1" / "results.csv").read_bytes()
            == (ROOT / "build" / "bench-campaign-default-2" / "results.csv").read_bytes())
    table(f"Default config, commands (wall, best of 3, campaigns once; results.csv of 1 and 2 "
          f"workers {'the same' if same else 'DIFFERENT'})",
          ("wall (s)", "x baseline", "cases/s"), rows)


#: The code a campaign's rows compare against (session 17 started from it).
CAMPAIGN_BASE = "fec0ebc"

#: The stages of a campaign case that :func:`case_stages` times: (label, module, object,
#: attribute). The plan's and the C loops' are not session 17's; "the rest" is what none of
#: them covers (the set-up of the loop and the replanner, the rows, the glue).
CASE_STAGES = (
    ("truth config", "flexbeam.campaign.cases", None, "truth_config"),
    ("assumptions: the truth's modes", "flexbeam.campaign.cases", None, "state_space"),
    ("assumptions: the spillover check", "flexbeam.campaign.cases", None, "spillover"),
    ("assumptions (all)", "flexbeam.campaign.cases", None, "assumptions"),
    ("metrics", "flexbeam.campaign.cases", None, "run_metrics"),
    ("C fast loop (C1)", "flexbeam.runtime", "FastLoop", "run_periods"),
    ("C fast loops (C3, ZVD)", "flexbeam.runtime", "PidLoop", "run"),
    ("plan: prepare", "flexbeam.outer.replanner", "Replanner", "prepare"),
    ("plan: start", "flexbeam.outer.replanner", "Replanner", "start"),
    ("plan: advance", "flexbeam.outer.replanner", "Replanner", "advance"),
    ("plan: advance_tail", "flexbeam.outer.replanner", "Replanner", "advance_tail"),
    ("C3/ZVD reference", "flexbeam.baselines.base", "TrackingController", "reference_samples"),
)


def case_stages(config: str, controllers: str, cases: int) -> dict:
    """CPU time (``time.process_time``) of each stage of ``cases`` rig cases of ``config``
    in this process (after two to warm up), ms a case: the functions of
    :data:`CASE_STAGES` wrapped, the controllers built before the BLAS limit as the
    campaign's parent builds them. Run in a subprocess per package (old and new)."""
    import importlib
    from collections import defaultdict

    from threadpoolctl import threadpool_limits

    import scipy.optimize  # noqa: F401  (as a campaign worker has it)
    from flexbeam.campaign import execute
    from flexbeam.campaign.spec import load_spec

    acc = defaultdict(float)
    for label, mod, cls, attr in CASE_STAGES:
        owner = importlib.import_module(mod)
        owner = getattr(owner, cls) if cls else owner
        fn = getattr(owner, attr)

        def timed(*a, _fn=fn, _label=label, **k):
            t0 = time.process_time()
            try:
                return _fn(*a, **k)
            finally:
                acc[_label] += time.process_time() - t0
        setattr(owner, attr, timed)
    text = Path(config).read_text()
    spec = load_spec(ROOT / "configs" / "campaigns" / "rig.toml").as_dict()
    names = controllers.split(",")
    execute._controllers(text, config)
    with threadpool_limits(limits=1):
        execute._run_batch(text, config, spec, 3, [0, 1], names)
        acc.clear()
        t0 = time.process_time()
        execute._run_batch(text, config, spec, 3, list(range(2, 2 + cases)), names)
        total = time.process_time() - t0
    out = {k: 1e3 * v / cases for k, v in acc.items()}
    covered = ("truth config", "assumptions (all)", "metrics", "C fast loop (C1)",
               "C fast loops (C3, ZVD)", "plan: prepare", "plan: start", "plan: advance",
               "plan: advance_tail", "C3/ZVD reference")
    out["the rest (set-up, rows, glue)"] = 1e3 * total / cases - sum(out.get(k, 0.0)
                                                                     for k in covered)
    out["a case (all)"] = 1e3 * total / cases
    return out


def campaign(cases: int, repeats: int = 2, stage_cases: int = 300) -> None:
    """The rig campaign of 2000 (``cases``) seed-3 cases on 2 workers: C1 of the default
    config, ``--controllers c1,c3,zvd`` of it and C1 of the switching config, as on
    :data:`CAMPAIGN_BASE` (its Python files over this install's C library) and as now,
    alternated (best wall of ``repeats``); ``results.csv`` compared byte for byte and
    ``summary.json`` but for what a run measures of itself (wall time, cases/s, memory,
    the folder). Then the stages of a case (:func:`case_stages`, CPU ms, ``stage_cases``
    cases in one process, old and new alternated) and C1's peak resident memory at two
    sizes as the run measured it (``summary.json``; ``bench/memory.py`` samples the whole
    process tree and measures up to 10^5 cases)."""
    import json
    import os
    import shutil
    import tempfile

    exe = str(Path(sys.executable).parent / "flexbeam")
    spec = ROOT / "configs" / "campaigns" / "rig.toml"
    own = ("wall_time_s", "cases_per_second", "memory", "results")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        envs = {"old": dict(os.environ, PYTHONPATH=str(_old_package(tmp / "old",
                                                                     CAMPAIGN_BASE))),
                "new": {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}}
        native = ROOT / "build" / "daqp-native"
        if (native / ".stamp").exists():     # session 19: DAQP built for this CPU, first
            envs["native DAQP"] = dict(envs["new"], PYTHONPATH=str(native))  # on the path

        def run(v, config, n, controllers, out):
            shutil.rmtree(out, ignore_errors=True)
            t0 = time.perf_counter()
            subprocess.run([exe, "campaign", str(config), "--cases", str(n), "--seed", "3",
                            "--spec", str(spec), "--controllers", controllers, "--workers",
                            "2", "--force", "--out", str(out)], check=True,
                           capture_output=True, env=envs[v], cwd=tmp)
            return time.perf_counter() - t0

        rows = []
        for config, controllers, goal in ((DEFAULT, "c1", 2000), (DEFAULT, "c1,c3,zvd", 1000),
                                          (CONFIG, "c1", 2000)):
            walls = {v: [] for v in envs}
            for _ in range(repeats):
                for v in envs:
                    walls[v].append(run(v, config, cases, controllers, tmp / f"run-{v}"))
            summ = {v: {k: x for k, x in json.loads((tmp / f"run-{v}" / "summary.json")
                                                    .read_text()).items() if k not in own}
                    for v in envs}

            def same(a, b):
                same_csv = ((tmp / f"run-{a}" / "results.csv").read_bytes()
                            == (tmp / f"run-{b}" / "results.csv").read_bytes())
                return ("yes" if same_csv and summ[a] == summ[b] else
                        f"NO (csv {'=' if same_csv else '!='}, summary "
                        f"{'=' if summ[a] == summ[b] else '!='})")
            for v in envs:
                w = min(walls[v])
                note = ("" if v == "old" else same("old", "new") if v == "new"
                        else f"{same('new', v)} vs new")
                rows.append((f"{config.name} x {controllers}, {v} (goal >= {goal} cases/s)", w,
                             cases / w, min(walls["old"]) / w, note))
        load = os.getloadavg()[0]
        table(f"Campaign, rig spec, {cases} cases, seed 3, 2 workers: {CAMPAIGN_BASE} (old) "
              f"against now{' and now with DAQP built for this CPU' if len(envs) > 2 else ''}, "
              f"alternated, best of {repeats} (load {load:.2f})",
              ("wall (s)", "cases/s", "x old", "same table"), rows)

        for config, controllers in ((DEFAULT, "c1"), (DEFAULT, "c1,c3,zvd")):
            got = {"old": [], "new": []}
            for _ in range(repeats):
                for v in ("old", "new"):
                    r = subprocess.run([sys.executable, str(Path(__file__).resolve()),
                                        "--case-stages", str(config), controllers,
                                        str(stage_cases)], check=True, capture_output=True,
                                       text=True, env=envs[v], cwd=tmp)
                    got[v].append(json.loads(r.stdout.splitlines()[-1]))
            best_of = {v: {k: min(g[k] for g in got[v] if k in g)
                           for k in got[v][0]} for v in got}
            keys = [k for k in best_of["old"] if k in best_of["new"]] + \
                [k for k in best_of["new"] if k not in best_of["old"]]
            rows = [(k, best_of["old"].get(k, float("nan")), best_of["new"][k],
                     best_of["old"].get(k, float("nan")) - best_of["new"][k]) for k in keys]
            table(f"A case's stages, {config.name} x {controllers}, CPU ms a case "
                  f"({stage_cases} cases in one process, best of {repeats}, alternated; load "
                  f"{os.getloadavg()[0]:.2f})", ("old", "new", "saved"), rows)

    rows = []
    for n in (cases // 4, cases):
        out = ROOT / "build" / f"bench-campaign-{n}"
        t0 = time.perf_counter()
        subprocess.run([exe, "campaign", str(CONFIG), "--cases", str(n), "--seed", "3",
                        "--spec", str(spec), "--controllers", "c1", "--workers", "2",
                        "--force", "--out", str(out)], check=True, capture_output=True)
        wall = time.perf_counter() - t0
        mem = json.loads((out / "summary.json").read_text())["memory"]
        rows.append((f"{n} cases, 2 workers", wall, n / wall,
                     mem["parent_peak_rss_bytes"] / 2**20,
                     mem["workers_peak_rss_bytes_sum"] / 2**20))
    slope = (rows[1][3] - rows[0][3]) / (cases - cases // 4) * 1e3
    rows.append(("parent's peak per 1000 cases (slope, MiB; the table about 2.1 of it)", "",
                 "", slope, ""))
    table(f"Campaign, rig spec, {CONFIG.name} x c1: peak resident memory as the run measured "
          "it (summary.json)", ("wall (s)", "cases/s", "parent MiB", "workers' sum MiB"), rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--skip-closed-loop", action="store_true")
    ap.add_argument("--skip-cli", action="store_true")
    ap.add_argument("--skip-campaign", action="store_true")
    ap.add_argument("--only", choices=("kernels", "replans", "search", "figures", "cli",
                                       "default", "equal-safety", "startup", "campaign"),
                    help="run one table only")
    ap.add_argument("--case-stages", nargs=3, metavar=("CONFIG", "CONTROLLERS", "CASES"),
                    help="print case_stages(...) as JSON (the campaign table's subprocess)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    if args.case_stages:
        import json

        config, controllers, n = args.case_stages
        print(json.dumps(case_stages(config, controllers, int(n))))
        return 0

    if args.only:
        with threadpool_limits(limits=1):
            {"kernels": kernels, "replans": replans_unknown, "search": planner_search,
             "figures": figures, "cli": cli, "default": default,
             "equal-safety": equal_safety, "startup": startup,
             "campaign": lambda: campaign(args.cases)}[args.only]()
        return 0
    if not args.skip_closed_loop:
        with threadpool_limits(limits=1):     # as campaign workers run: tiny matrices
            closed_loop()
            kernels()
            default()
            replans_unknown()
            planner_search()
            equal_safety()
        figures()
    if not args.skip_cli:
        cli()
        startup()
    if not args.skip_campaign:
        campaign(args.cases)
    print(f"\nmax RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
