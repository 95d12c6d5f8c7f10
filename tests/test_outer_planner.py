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


def _fresh_search(cfg, design, x0, target):
    from flexbeam.outer.setup import planner_for

    pl, _ = planner_for(cfg, design=design)
    return pl.solve(x0, target)


def test_learned_horizons_skip_solves_and_leave_every_plan_bit_identical(hiwin, design):
    """A planner that remembers the minimum horizons of the rest-to-rest moves it searched
    skips the solves they predict; every plan is still the fresh full search's, bit for bit,
    and so is its last horizon (the next warm start)."""
    from flexbeam.outer.setup import planner_for

    learner, _ = planner_for(hiwin, design=design)
    fresh, _ = planner_for(hiwin, design=design)
    g = learner.grid
    rng = np.random.default_rng(7)
    lengths = np.r_[np.linspace(0.01, 0.38, 12), rng.uniform(0.01, 0.38, 14)]
    skipped = 0
    for k, s in enumerate(lengths):
        a = float(rng.uniform(0.0, 0.4 - s))
        start, target = (a, a + s) if k % 2 else (a + s, a)
        learner.reset()
        fresh.reset()
        fresh._horizons = ([], [])              # a planner that never learns
        x0 = g.rest_state(start)
        p, q = learner.solve(x0, target), fresh.solve(x0, target)
        assert p.status == q.status == PlanStatus.OPTIMAL
        assert p.u.tobytes() == q.u.tobytes() and p.x.tobytes() == q.x.tobytes()
        assert learner._last_steps == fresh._last_steps == p.steps
        skipped += q.solves - p.solves
    assert skipped > 3 * len(lengths) // 2      # most moves after the first dozen skip solves


def test_moves_from_a_rounded_rest_use_the_learned_horizons_and_stay_bit_identical(hiwin,
                                                                                   design):
    """In a run whose targets are not known in advance, each move starts where the last one
    ended: the propagated x_r is a rest state up to rounding, not exactly. Those starts are
    predicted from the learned table too (within NEAR_REST); every segment of the run equals,
    bit for bit, that of a run whose planner never learns, and solves are skipped."""
    from flexbeam.outer.replanner import Replanner
    from flexbeam.outer.setup import planner_for
    from flexbeam.outer.timeoptimal import NEAR_REST

    learner, _ = planner_for(hiwin, design=design)
    fresh, _ = planner_for(hiwin, design=design)
    g = learner.grid
    T = hiwin.outer.period
    goals = np.random.default_rng(11).uniform(g.lower[2], g.upper[2], 16)
    runs = [Replanner(learner, T), Replanner(fresh, T)]
    for rp in runs:
        rp.start(g.rest_state(0.0), float(goals[0]))
    rounded, solves = 0, [0, 0]
    for k in range(1, 16 * 40):
        tgt = float(goals[k // 40])
        x_next = runs[0].propagate(runs[0].x_r, runs[0].segment.u)
        fresh._horizons = ([], [])                 # a planner that never learns
        segs = []
        for i, rp in enumerate(runs):
            s0 = rp.planner.solves
            segs.append(rp.advance(tgt))
            solves[i] += rp.planner.solves - s0
        if tgt != float(goals[(k - 1) // 40]):      # a new move starts at x_next
            off = max(np.max(np.abs(x_next[:-2])), abs(x_next[-1]))
            rounded += 0 < off <= NEAR_REST
        a, b = segs
        assert a.u.tobytes() == b.u.tobytes() and a.x_start.tobytes() == b.x_start.tobytes()
        assert a.status == b.status
    assert learner._last_steps == fresh._last_steps
    assert rounded >= 8                            # the case this test is about
    assert solves[0] < 0.9 * solves[1]            # 106 against 132 when written


@pytest.mark.parametrize("shift", [-6, 6])
def test_a_wrong_learned_horizon_is_refuted_and_the_full_search_runs(hiwin, design, shift):
    """A table that predicts a minimum horizon too short (the horizons at and above it are
    infeasible) or too long (the one below it is feasible) is refuted: the plan, its horizon
    and the warm-start rows are those of the full search."""
    from flexbeam.outer.setup import planner_for

    pl, _ = planner_for(hiwin, design=design)
    g = pl.grid
    x0, target = g.rest_state(0.12), 0.31
    ref = _fresh_search(hiwin, design, x0, target)
    # refuted: no plan, and the search's state is left as it was
    pl.solve(g.rest_state(0.3), 0.05)
    state = (pl._active_hint.copy(), pl._last_steps)
    xd = g.rest_state(target)
    lo = pl.lower_bound_steps(x0, xd)
    wrong = ref.steps + shift
    assert pl._search_predicted(x0, xd, lo, lo + 1, wrong, wrong) is None
    assert np.array_equal(pl._active_hint, state[0]) and pl._last_steps == state[1]
    pl.reset()
    pl._horizons = ([0.0, 1.0], [ref.steps + shift] * 2)
    p = pl.solve(x0, target)
    assert p.u.tobytes() == ref.u.tobytes() and p.steps == ref.steps
    assert p.solves > ref.solves                # the refuted attempt cost solves
    assert pl._horizons == ([0.0, pytest.approx(0.19), 1.0],
                            [ref.steps + shift, ref.steps, ref.steps + shift])  # learned
