"""The plan cache: its mirror symmetry against direct solves, its rest test, and the runs that use it."""

from dataclasses import replace

import numpy as np
import pytest

from flexbeam.config import Box
from flexbeam.inner.design import design_inner
from flexbeam.outer.plan_cache import REST_TOLERANCE, PlanCache, mirror_centre
from flexbeam.outer.setup import planner_for
from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1


@pytest.fixture(scope="module")
def planner(hiwin):
    p, _ = planner_for(hiwin, design=design_inner(hiwin))
    return p


def test_mirror_centre_is_the_middle_of_the_base_range(planner, hiwin):
    lo, hi = hiwin.constraints.reference.bounds("base_position")
    assert mirror_centre(planner) == pytest.approx(0.5 * (lo + hi), abs=1e-12)


@pytest.mark.parametrize("a,b", [(0.0, 0.4), (0.05, 0.3), (0.4, 0.1)])
def test_a_mirrored_plan_is_the_direct_solve(planner, a, b):
    """The mirror image of the plan a -> b is the plan the planner finds for 2c-a -> 2c-b
    (an independent solve): same horizon, inputs equal to the solver's tolerance."""
    g = planner.grid
    c = mirror_centre(planner)
    planner.reset()
    direct = planner.solve(g.rest_state(2 * c - a), 2 * c - b)
    cache = PlanCache(planner, symmetric=True)
    cache.store(g.rest_state(a), planner.solve(g.rest_state(a), b))
    served = cache.lookup(g.rest_state(2 * c - a), 2 * c - b)
    assert served is not None and cache.hits == {"exact": 0, "mirror": 1}
    assert served.steps == direct.steps
    np.testing.assert_allclose(served.u, direct.u, rtol=0, atol=1e-8 * g.budget)
    np.testing.assert_allclose(served.x[-1], g.rest_state(2 * c - b), atol=1e-9)


def test_no_mirror_when_the_constraints_are_not_symmetric(hiwin):
    """A deflection range that is not symmetric about 0 breaks the symmetry: no mirror."""
    box = hiwin.constraints.reference
    lo, hi = box.bounds("tip_deflection")
    bounds = {k: box.bounds(k) for k in ("tip_deflection", "tip_deflection_rate",
                                         "base_position", "base_velocity")}
    bounds["tip_deflection"] = (0.9 * lo, hi)
    cfg = replace(hiwin, constraints=replace(hiwin.constraints, reference=Box(**bounds)))
    p, _ = planner_for(cfg, design=design_inner(cfg))
    assert mirror_centre(p) is None
    cache = PlanCache(p, symmetric=True)
    g = p.grid
    cache.store(g.rest_state(0.0), p.solve(g.rest_state(0.0), 0.3))
    assert cache.lookup(g.rest_state(0.4), 0.1) is None          # the mirror of 0 -> 0.3
    assert cache.lookup(g.rest_state(0.0), 0.3) is not None      # the same move


def test_only_rest_states_are_served(planner):
    g = planner.grid
    cache = PlanCache(planner, symmetric=True)
    plan = planner.solve(g.rest_state(0.0), 0.4)
    moving = g.rest_state(0.0)
    moving[-1] = 1e-3
    cache.store(moving, plan)
    assert len(cache) == 0
    cache.store(g.rest_state(0.0), plan)
    near = g.rest_state(0.0) + 0.5 * REST_TOLERANCE
    assert cache.lookup(near, 0.4) is not None
    assert cache.lookup(moving, 0.4) is None
    assert cache.lookup(g.rest_state(0.0), 0.3) is None


def test_the_exact_cache_serves_the_solve_itself(planner):
    g = planner.grid
    cache = PlanCache(planner)
    x0 = g.rest_state(0.0)
    first = cache.solve(x0, 0.4)
    again = cache.lookup(x0.copy(), 0.4)
    assert again is first
    assert cache.lookup(x0 + 1e-15, 0.4) is None and cache.lookup(x0, 0.3) is None
    brake = cache.solve(x0, 1.0)                  # outside X': a fallback, served as it is
    assert brake.status != "optimal" and cache.lookup(x0, 1.0) is brake


def test_runs_with_the_first_plan_prepared_are_unchanged_and_the_option_plans_all(hiwin):
    """Default: the first plan is solved before the run and served by the exact cache; the
    run is bit-identical to the run that solves it in period 1 (the behaviour before the
    cache). plan_cache=True (square:0,0.4@0.5): every move solved before the run (one solve,
    the return move by the mirror), no solve during it; u_r equal to 1e-12 V (the same optimum
    computed another way), the closed loop within a few sensor quanta (quantisation and the
    switching law amplify the 1e-14 V difference, so this is an option, not the default)."""
    import flexbeam.simulation.closed_loop as cl

    kw = dict(duration=2.0, target=parse_target("square:0,0.4@0.5"),
              disturbance=parse_disturbance("none", 1.0))
    r = simulate_c1(hiwin, **kw)
    real = cl.PlanCache
    try:
        cl.PlanCache = lambda p, symmetric=False: None      # the run as before the cache
        ref = simulate_c1(hiwin, design=r.design, **kw)
    finally:
        cl.PlanCache = real
    for k in r.log:
        np.testing.assert_array_equal(r.log[k], ref.log[k], err_msg=k)
    assert r.prepare_time_s > 0 and ref.prepare_time_s == 0
    s = simulate_c1(hiwin, design=r.design, plan_cache=True, **kw)
    changes = [k for k, st in enumerate(s.replan_status) if st == "optimal"]
    assert len(changes) == 4
    np.testing.assert_allclose(s.log["u_r"], ref.log["u_r"], rtol=0, atol=1e-12)
    q = hiwin.simulation.sensor_resolution
    for k in ("tip_position", "base_position"):
        assert np.max(np.abs(s.log[k] - ref.log[k])) <= 5 * q, k


def _segments_one_by_one(planner, cache, x0, targets, T):
    from flexbeam.outer.replanner import Replanner

    planner.reset()
    rp = Replanner(planner, T, cache=cache)
    rp.start(x0, targets[0])
    return rp, [rp.advance(t) for t in targets[1:]]


def test_advance_tail_is_the_advance_calls_bit_for_bit(planner, hiwin):
    """Replanner.advance_tail(target, c) leaves the state and gives the u_r and x_r of c
    calls of advance(target): a move to 0.3, then a run of 40 periods at it, then a move back
    (refused at first: the plan is for another target)."""
    from flexbeam.outer.replanner import Replanner

    T = hiwin.outer.period
    x0 = planner.grid.rest_state(0.0)
    targets = [0.3] * 42 + [0.1] * 3
    ref, segs = _segments_one_by_one(planner, None, x0, targets, T)
    planner.reset()
    rp = Replanner(planner, T)
    rp.start(x0, targets[0])
    first = rp.advance(0.3)
    U0, _ = rp.advance_tail(0.1, 3)
    assert len(U0) == 0 and rp.k == 1                 # another target: nothing done
    U, X = rp.advance_tail(0.3, 40)
    assert U.shape == (40, rp.steps_per_period) and rp.k == 41
    # the plan is used up within the 40 periods: the periods after it (u_r = 0, the
    # shortened loop of advance_tail) are compared too
    assert U[0].any() and not U[-5:].any()
    np.testing.assert_array_equal(first.u, segs[0].u)
    for i in range(40):
        np.testing.assert_array_equal(U[i], segs[1 + i].u)
        np.testing.assert_array_equal(X[i], segs[1 + i].x_start)
    assert rp.segment.status == segs[40].status == "tail"
    np.testing.assert_array_equal(rp.x_r, segs[40].x_start)
    tail = [rp.advance(t) for t in targets[42:]]
    for a, b in zip(tail, segs[41:]):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.x_start, b.x_start)
        assert a.status == b.status
    assert len(rp.latencies) == len(ref.latencies)


def test_a_run_whose_targets_are_known_is_planned_before_it(planner, hiwin, monkeypatch):
    """prepare(ahead=...) runs the outer loop over the known targets before the run: the run
    then asks the planner nothing (every replan a lookup of the exact cache) and its segments
    equal, bit for bit, those of a replanner without a cache that solves during the run.
    (Here without the persistent cache: the plans are solved in this process.)"""
    from flexbeam.outer.replanner import Replanner

    monkeypatch.setenv("FLEXBEAM_CACHE", "off")

    T = hiwin.outer.period
    g = planner.grid
    x0 = g.rest_state(0.0)
    targets = [0.4] * 30 + [0.0] * 30 + [0.25] * 10
    _, segs = _segments_one_by_one(planner, None, x0, targets, T)
    planner.reset()
    cache = PlanCache(planner)
    rp = Replanner(planner, T, cache=cache)
    rp.start(x0, targets[0])
    rp.prepare(targets[1], ahead=np.array(targets[1:]))
    solves = planner.solves
    run = [rp.advance(t) for t in targets[1:]]
    assert planner.solves == solves
    # the run's replans (3), and the copy's own lookup of the first plan, solved in prepare
    assert cache.hits["exact"] == 1 + sum(s.status != "tail" for s in segs) == 4
    for a, b in zip(run, segs):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.x_start, b.x_start)


def test_simulate_with_known_targets_equals_the_run_that_asks_every_period(hiwin, tmp_path,
                                                                          monkeypatch):
    """simulate_c1 with a target on arrays (the outer loop run before the run, runs of one
    target in one call) equals the run with the same target called once per period (no
    samples: neither applies), bit for bit, both when the plans are solved (and written to
    the persistent cache) and when they are read back from it."""
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    tg = parse_target("square:0,0.4@0.5")
    kw = dict(duration=2.0, disturbance=parse_disturbance("none", 1.0))
    solved = simulate_c1(hiwin, target=tg, **kw)
    read = simulate_c1(hiwin, design=solved.design, target=tg, **kw)
    assert len(list((tmp_path / "prepared-runs").iterdir())) == 1
    plain = simulate_c1(hiwin, design=solved.design, target=lambda t: tg(t), **kw)
    for r in (solved, read):
        for k in r.log:
            np.testing.assert_array_equal(r.log[k], plain.log[k], err_msg=k)
        np.testing.assert_array_equal(r.x_ref, plain.x_ref)
        assert r.replan_status == plain.replan_status
        assert len(r.replan_latency_s) == len(plain.replan_latency_s)


def test_a_run_with_unknown_targets_loads_the_fallback_solver_before_any_solve(hiwin,
                                                                              monkeypatch):
    """A target without ``samples`` may make a replan search during the run, and a solve DAQP
    cannot decide goes to HiGHS (scipy.optimize: 0.3 s of import in a process whose grid came
    from the cache). simulate_c1 then loads it before the run's first solve; a target on
    arrays (every plan prepared before the run) does not."""
    from flexbeam.outer.timeoptimal import TimeOptimalPlanner

    monkeypatch.setenv("FLEXBEAM_CACHE", "off")       # the prepared plans are solved
    pl, _ = planner_for(hiwin)
    events = []
    solve = pl.solve
    monkeypatch.setattr(pl, "solve", lambda x0, t, guess=None: events.append("solve")
                        or solve(x0, t, guess))
    monkeypatch.setattr(TimeOptimalPlanner, "load_fallback",
                        staticmethod(lambda: events.append("load")))
    tg = parse_target("square:0,0.2@0.3")
    kw = dict(duration=1.0, disturbance=parse_disturbance("none", 1.0), planner=pl)
    simulate_c1(hiwin, target=lambda t: tg(t), **kw)
    assert events[0] == "load" and events.count("load") == 1 and "solve" in events
    events.clear()
    simulate_c1(hiwin, target=tg, **kw)
    assert "load" not in events and "solve" in events
