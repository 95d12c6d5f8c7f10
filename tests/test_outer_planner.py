"""Time-optimal planner (28): minimality cross-checked by two solvers, constraints between samples,
the paper's reference figures, warm start, fallbacks, and the online algorithm (30)-(31)."""

from collections import Counter

import numpy as np
import pytest

from flexbeam.inner.design import design_inner
from flexbeam.outer import PlanStatus, TimeOptimalPlanner, reference_grid
from flexbeam.outer.replanner import Replanner


@pytest.fixture(scope="module")
def design(hiwin):
    return design_inner(hiwin)


def _planner(cfg, design, Ts, budget=None, solver="daqp"):
    g = reference_grid(cfg, design.model, budget or design.reference_input_limit, Ts)
    return TimeOptimalPlanner(g, 400, force_constant=cfg.stage.force_constant,
                              viscous_friction=cfg.stage.viscous_friction, solver=solver)


def check_plan(plan, grid, target):
    assert plan.feasible and np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.x))
    assert np.max(np.abs(plan.u)) <= grid.budget * (1 + 1e-12)
    np.testing.assert_allclose(plan.x[-1], grid.rest_state(target), atol=1e-9)
    y = plan.x @ grid.H.T
    assert np.all(y >= grid.lower - 1e-9 * (grid.upper - grid.lower))
    assert np.all(y <= grid.upper + 1e-9 * (grid.upper - grid.lower))
    # continuous time: 40 points per interval stay inside the (untightened) X'
    _, yc = grid.dense_outputs(plan.x[0], plan.u, per_step=40)
    assert np.all(yc >= grid.raw_lower - 1e-9) and np.all(yc <= grid.raw_upper + 1e-9)
    return yc


@pytest.mark.parametrize("Ts,expected", [(0.02, 0.46), (0.005, 0.435)])
def test_paper_reference_figures(hiwin, hiwin_paper, design, Ts, expected):
    """Paper's budget u_M - d - eps = 6.125 V and X': about 0.44 s at 20 ms, 0.43 s at 5 ms;
    our inter-sample constraint makes the 20 ms plan one step longer. Binding: deflection rate.
    (The paper's X'; configs/hiwin-switching.toml tightens it, N26.)"""
    from dataclasses import replace

    cfg = replace(hiwin, constraints=hiwin_paper.constraints)
    pl = _planner(cfg, design, Ts, budget=6.125)
    plan = pl.solve(pl.grid.rest_state(0.0), 0.4)
    assert plan.status == PlanStatus.OPTIMAL
    assert plan.t_f == pytest.approx(expected, abs=1e-9)
    yc = check_plan(plan, pl.grid, 0.4)
    usage = np.abs(yc).max(axis=0) / np.maximum(np.abs(pl.grid.raw_lower), pl.grid.raw_upper)
    assert np.argmax(usage[[0, 1, 3]]) == 1 and usage[1] > 0.99   # tip deflection rate binds


def test_certified_budget_plan(hiwin, design):
    pl = _planner(hiwin, design, 0.005)
    plan = pl.solve(pl.grid.rest_state(0.0), 0.4)
    check_plan(plan, pl.grid, 0.4)
    assert 0.40 < plan.t_f < 0.55          # 0.45 s with the 4.12 V budget


def test_minimal_horizon_cross_checked_by_highs(hiwin, design):
    rng = np.random.default_rng(21)
    pd = _planner(hiwin, design, 0.02)
    ph = _planner(hiwin, design, 0.02, solver="highs")
    for _ in range(6):
        p0, p1 = rng.uniform(0.0, 0.4, 2)
        x0 = pd.grid.rest_state(p0)
        x0[1] = rng.uniform(-0.3, 0.3) * 0.05 / design.model.modes.phi_tip[0]
        plan = pd.solve(x0, p1)
        check_plan(plan, pd.grid, p1)
        N = plan.steps
        assert ph.solve_horizon(x0, pd.grid.rest_state(p1), N)[0] == "feasible"
        assert ph.solve_horizon(x0, pd.grid.rest_state(p1), N - 1)[0] == "infeasible"
        assert ph.solve(x0, p1).steps == N


def test_feasibility_is_monotone_and_lower_bound_is_infeasible(hiwin, design):
    pl = _planner(hiwin, design, 0.02)
    x0, xd = pl.grid.rest_state(0.0), pl.grid.rest_state(0.4)
    N = pl.solve(x0, 0.4).steps
    verdicts = [pl.solve_horizon(x0, xd, k)[0] for k in range(N - 4, N + 5)]
    assert verdicts == ["infeasible"] * 4 + ["feasible"] * 5
    lb = pl.lower_bound_steps(x0, xd)
    assert 0 < lb < N and pl.solve_horizon(x0, xd, lb)[0] == "infeasible"


def test_tail_of_an_optimal_plan_is_optimal(hiwin, design):
    pl = _planner(hiwin, design, 0.02)
    plan = pl.solve(pl.grid.rest_state(0.0), 0.4)
    for k in (1, 5, 10):
        again = pl.solve(plan.x[k], 0.4, guess=3)
        assert again.steps == plan.steps - k


def test_fallbacks_never_raise_or_return_nan(hiwin, design):
    pl = _planner(hiwin, design, 0.02)
    g = pl.grid
    phi = design.model.modes.phi_tip[0]
    bad = g.rest_state(0.2)
    bad[0] = 0.0049 / phi                      # deflection outside X' (0.0048): X_c excludes it
    p = pl.solve(bad, 0.3)
    assert p.status in (PlanStatus.FALLBACK_BRAKE, PlanStatus.FALLBACK_HOLD) and p.message
    assert np.all(np.isfinite(p.u)) and np.all(np.isfinite(p.x))
    p = pl.solve(g.rest_state(0.1), 0.5)       # target outside X'
    assert p.status == PlanStatus.FALLBACK_BRAKE and "outside X'" in p.message
    assert abs(p.target - 0.1) < 1e-6 and np.all(np.isfinite(p.u))
    p = pl.solve(np.full(4, np.nan), 0.2)
    assert p.status == PlanStatus.FALLBACK_HOLD and np.all(np.isfinite(p.u))
    moving = g.rest_state(0.39)
    moving[3] = 1.9                             # too fast to stop before the X' base limit?
    p = pl.solve(moving, 0.4)
    assert np.all(np.isfinite(p.u)) and p.status in (PlanStatus.OPTIMAL, PlanStatus.FALLBACK_BRAKE,
                                                      PlanStatus.FALLBACK_HOLD)


def test_replanner_square_wave(hiwin, design):
    pl = _planner(hiwin, design, 0.005)
    r = Replanner(pl, 0.02)
    r.start(pl.grid.rest_state(0.0), 0.4)
    states, statuses = [], []
    for k in range(1, 1500):                   # 30 s: 0 -> 0.4 -> 0 every 15 s
        target = 0.4 if (k * 0.02) % 30 < 15 else 0.0
        seg = r.advance(target)
        statuses.append(seg.status)
        states.append(seg.x_start)
        assert np.all(np.isfinite(seg.u)) and np.max(np.abs(seg.u)) <= pl.grid.budget + 1e-12
    X = np.array(states)
    y = X @ pl.grid.H.T
    assert np.all(y >= pl.grid.raw_lower - 1e-9) and np.all(y <= pl.grid.raw_upper + 1e-9)
    c = Counter(statuses)
    assert c[PlanStatus.OPTIMAL] == 2 and c[PlanStatus.TAIL] == 1497
    t = np.arange(1, 1500) * 0.02
    assert np.all(np.abs(X[(t > 1.0) & (t < 15)][:, 2] - 0.4) < 1e-9)
    assert np.all(np.abs(X[t > 16.0][:, 2]) < 1e-9)


def test_replanner_target_change_mid_move(hiwin, design):
    pl = _planner(hiwin, design, 0.02)
    r = Replanner(pl, 0.02)
    r.start(pl.grid.rest_state(0.0), 0.4)
    for _k in range(8):
        r.advance(0.4)
    seg = r.advance(0.1)                       # reverse while moving
    assert seg.status == PlanStatus.OPTIMAL
    for _k in range(100):
        seg = r.advance(0.1)
    np.testing.assert_allclose(seg.x_start, pl.grid.rest_state(0.1), atol=1e-9)


def _full_search(planner, x0, target):
    """The search without the reach table (what the planner did before it): bisection from
    the centre-of-mass bound, the horizons decided by the QPs alone."""
    saved = planner._reach
    planner._reach = np.zeros(1)            # reach_horizon -> None: no start, no proof
    try:
        planner.reset()
        return planner.solve(x0, target)
    finally:
        planner._reach = saved


def test_the_reach_is_the_lp_maximum_and_bounds_the_qp(hiwin, design):
    """D_N of the reach table against HiGHS on the same LP (independent solver), and its
    meaning checked by the planner's own QP: a move 1e-5 longer than D_N is infeasible in N
    steps, one 1e-5 shorter feasible (in the middle of the range, where the base-position
    bounds do not bind)."""
    from scipy.optimize import linprog

    from flexbeam.outer.setup import planner_for

    pl, _ = planner_for(hiwin, design=design)
    g = pl.grid
    span = g.upper[2] - g.lower[2]
    reach = pl.rest_reach()
    assert reach[0] == 0.0 and np.all(np.diff(reach) >= 0)
    raw = g.raw_upper[2] - g.raw_lower[2]
    assert reach[-1] >= raw > reach[-2]      # stops at the whole range of X'
    # the law's relaxed problem (base-position bounds dropped) shares the same table, bounded
    # by X' (its moves stay in X'): not one LP per horizon up to max_horizon
    from flexbeam.outer.mpqp import relaxed_planner

    assert np.array_equal(relaxed_planner(pl).rest_reach(), reach)
    for N in (12, 37, 64, 85, len(reach) - 1):
        c = pl.condensed(N)
        r = N * c.rows_per_step
        keep = np.ones(r, dtype=bool)
        keep[2::4] = False                                        # the base-position rows
        A, lo, hi = c.R[:r, :N][keep], c.lower[:r][keep], c.upper[:r][keep]
        T = np.delete(c.Gam[N][:, :N], -2, axis=0)
        res = linprog(-c.Gam[N][-2, :N], A_ub=np.vstack([A, -A]), b_ub=np.r_[hi, -lo],
                      A_eq=T, b_eq=np.zeros(len(T)), bounds=(-g.budget, g.budget),
                      method="highs")
        assert res.status == 0
        assert reach[N] == pytest.approx(-res.fun, rel=1e-7, abs=1e-12)
        mid = 0.5 * (g.lower[2] + g.upper[2])
        for factor, expected in ((1 + 1e-5, "infeasible"), (1 - 1e-5, "feasible")):
            s = reach[N] * factor
            if 0 < s < span:
                x0, xd = g.rest_state(mid - s / 2), g.rest_state(mid + s / 2)
                assert pl.solve_horizon(x0, xd, N)[0] == expected, (N, factor)


def test_the_reach_table_finds_the_minimum_horizon_in_one_solve(hiwin, design):
    """Seeded random rest-to-rest moves, both directions, of every length (down to 1e-7 m,
    up to the whole range, a third of them ending at a base-position bound): the minimum
    horizon is the full search's, the plan equals it to solver rounding, and a move is one
    solve unless the bounds bind. The horizon below is infeasible by the planner's own QP."""
    from flexbeam.outer.setup import planner_for

    pl, _ = planner_for(hiwin, design=design)
    g = pl.grid
    span = g.upper[2] - g.lower[2]
    rng = np.random.default_rng(2026)
    single = 0
    lengths = np.r_[10 ** rng.uniform(-7, -2, 8), rng.uniform(0, span, 16), span * (1 - 1e-9)]
    for k, s in enumerate(lengths):
        a = g.lower[2] + rng.uniform(0, span - s) if k % 3 else g.upper[2] - s
        start, target = (a, a + s) if k % 2 else (a + s, a)
        x0 = g.rest_state(start)
        pl.reset()
        p = pl.solve(x0, target)
        q = _full_search(pl, x0, target)
        assert p.status == q.status == PlanStatus.OPTIMAL, (start, target)
        assert p.steps == q.steps, (start, target)
        np.testing.assert_allclose(p.u, q.u, rtol=0, atol=1e-9 * g.budget)
        assert pl.solve_horizon(x0, g.rest_state(target), p.steps - 1)[0] == "infeasible"
        single += p.solves == 1
        assert p.solves <= q.solves
    assert single >= len(lengths) - 3


def test_a_replan_from_a_rounded_rest_is_one_solve(hiwin, design):
    """Targets not known in advance: each move starts where the last ended, a rest state up
    to rounding (within NEAR_REST). Each replan is one solve, and every segment equals that
    of a run whose planner has no reach table, to solver rounding."""
    from flexbeam.outer.setup import planner_for
    from flexbeam.outer.timeoptimal import NEAR_REST

    fast, _ = planner_for(hiwin, design=design)
    full, _ = planner_for(hiwin, design=design)
    g = fast.grid
    T = hiwin.outer.period
    goals = np.random.default_rng(11).uniform(g.lower[2], g.upper[2], 12)
    runs = [Replanner(fast, T), Replanner(full, T)]
    for rp in runs:
        rp.start(g.rest_state(0.0), float(goals[0]))
    full._reach = np.zeros(1)
    rounded, solves = 0, [[], []]
    for k in range(1, 12 * 40):
        tgt = float(goals[k // 40])
        x_next = runs[0].propagate(runs[0].x_r, runs[0].segment.u)
        segs = []
        for i, rp in enumerate(runs):
            s0 = rp.planner.solves
            segs.append(rp.advance(tgt))
            if rp.planner.solves > s0:
                solves[i].append(rp.planner.solves - s0)
        if tgt != float(goals[(k - 1) // 40]):      # a new move starts at x_next
            off = max(np.max(np.abs(x_next[:-2])), abs(x_next[-1]))
            rounded += 0 < off <= NEAR_REST
        a, b = segs
        assert a.status == b.status
        np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-9 * g.budget)
        np.testing.assert_allclose(a.x_start, b.x_start, rtol=0, atol=1e-12)
    assert rounded >= 6                            # the case this test is about
    assert solves[0] == [1] * len(solves[0]) and len(solves[0]) == 12
    assert sum(solves[1]) > 3 * len(solves[1])    # the search without the table


def test_session_15_keeps_every_mid_move_replan(hiwin, design):
    """Seeded random targets 0.1-0.3 s apart, so that most replans start mid-move (no reach
    table there: the bisection runs). At every replan with a search of a run, the planner
    as it is (a search's row pool, warm rounds of row generation) and one without either
    (``row_pool=False, warm_rounds=False``: the search of session 14) solve the same start
    and target, in the same order: the same status and minimum horizon, the plan within
    1e-9 u_bar. The horizon below each mid-move minimum is infeasible by the full QP, and
    the planner as it is needs fewer DAQP calls. (Two runs side by side drift apart: each
    minimum-time plan magnifies a difference of its start, 1e-12 V per plan became 1e-8 V
    over a run; N47, session 15.)"""
    from flexbeam.outer.setup import planner_for

    new, _ = planner_for(hiwin, design=design)
    old, _ = planner_for(hiwin, design=design)
    driver, _ = planner_for(hiwin, design=design)      # the run's own planner
    old.row_pool = old.warm_rounds = False
    assert new.row_pool and new.warm_rounds
    calls = [0, 0]
    for i, pl in enumerate((new, old)):
        def counted(*a, _i=i, _f=pl._daqp, **kw):
            calls[_i] += 1
            return _f(*a, **kw)
        pl._daqp = counted
    g = new.grid
    T = hiwin.outer.period
    mid = 0
    for seed, dwell in ((5, 0.1), (6, 0.2), (7, 0.3)):
        per = int(round(dwell / T))
        goals = np.random.default_rng(seed).uniform(g.lower[2], g.upper[2], 12)
        new.reset()
        old.reset()
        rp = Replanner(driver, T)
        rp.start(g.rest_state(0.0), float(goals[0]))
        for k in range(1, 12 * per):
            tgt = float(goals[k // per])
            x_next = rp.propagate(rp.x_r, rp.segment.u)
            reuse = rp.plan is not None and rp.plan.target == tgt and rp.plan.feasible
            rp.advance(tgt)
            if reuse:
                continue
            p, q = new.solve(x_next, tgt), old.solve(x_next, tgt)
            assert p.status == q.status and p.steps == q.steps, (seed, k)
            np.testing.assert_allclose(p.u, q.u, rtol=0, atol=1e-9 * g.budget)
            if new._rest_move_length(x_next, g.rest_state(tgt)) is None:
                mid += 1
                s = new.solve_horizon(x_next, g.rest_state(tgt), p.steps - 1)[0]
                assert s == "infeasible", (seed, k)
    assert mid >= 25                                  # the case this test is about
    assert calls[0] < 0.9 * calls[1], calls           # 454 against 570 when written


def test_a_rest_to_rest_plan_has_the_bits_of_session_14s_search(hiwin, design):
    """The row pool and warm rounds serve searches from a moving start only: 40 seeded
    rest-to-rest moves (1e-6 m to the whole range, some ending at a bound) get the same
    plans bit for bit with them on and with both off, so a campaign case's plan and a
    square wave's keep their bits (``results.csv`` of the rig campaign is byte-identical)."""
    from flexbeam.outer.setup import planner_for

    new, _ = planner_for(hiwin, design=design)
    old, _ = planner_for(hiwin, design=design)
    old.row_pool = old.warm_rounds = False
    assert new.row_pool and new.warm_rounds
    g = new.grid
    rng = np.random.default_rng(11)
    lo, hi = g.lower[2], g.upper[2]
    starts = rng.uniform(lo, hi, 40)
    ends = rng.uniform(lo, hi, 40)
    ends[:5] = starts[:5] + rng.choice([-1, 1], 5) * 10.0 ** rng.uniform(-6, -3, 5)
    ends[5:10] = rng.choice([lo, hi], 5)
    for a, b in zip(starts, np.clip(ends, lo, hi)):
        new.reset()
        old.reset()
        p, q = new.solve(g.rest_state(float(a)), float(b)), old.solve(g.rest_state(float(a)),
                                                                      float(b))
        assert p.status == q.status and p.steps == q.steps, (a, b)
        assert np.asarray(p.u).tobytes() == np.asarray(q.u).tobytes(), (a, b)


def test_warm_rounds_lay_the_multipliers_out_for_the_grown_rows():
    """The start of a round of row generation: the last round's multipliers (3 variable
    bounds, rows 2 and 7, one terminal row) laid out for rows 0, 2, 5, 7: zeros at the
    added rows 0 and 5, the rest where their rows went."""
    from flexbeam.outer.timeoptimal import _grow_multipliers

    lam = np.array([1.0, -2.0, 0.0, 0.5, -0.25, 3.0])
    out = _grow_multipliers(lam, 3, np.array([2, 7]), np.array([0, 2, 5, 7]))
    np.testing.assert_array_equal(out, [1.0, -2.0, 0.0, 0.0, 0.5, 0.0, -0.25, 3.0])
