"""The horizon table: guesses of a replan's minimum horizon mid-move, and the search from them."""

import math

import numpy as np
import pytest

from flexbeam.config import ConfigError, parse_config
from flexbeam.inner.design import design_inner
from flexbeam.outer.horizon_table import (NEIGHBOURS, HorizonTable, build_horizon_table,
                                          horizon_table)
from flexbeam.outer.replanner import Replanner
from flexbeam.outer.setup import planner_for

#: Entries of the tests' tables: small, so that a table is made in a few seconds.
ENTRIES = 600


@pytest.fixture(scope="module")
def design(hiwin):
    return design_inner(hiwin)


@pytest.fixture(scope="module")
def table(hiwin, design):
    planner, _ = planner_for(hiwin, design=design)
    return build_horizon_table(planner, ENTRIES, seed=1)


class _Monotone:
    """A stand-in for the planner's solves: horizon ``N`` is feasible iff ``N >= n_star``;
    the 'plan' is the horizon itself; every call is counted."""

    def __init__(self, n_star):
        self.n_star, self.calls = n_star, []

    def __call__(self, N):
        self.calls.append(N)
        return ("feasible", N) if N >= self.n_star else ("infeasible", None)


def test_the_gallop_finds_the_minimum_horizon_from_any_guess(hiwin, design):
    """Every minimum horizon 1..60 from every guess 1..70 and two known-infeasible lower
    bounds: the least feasible horizon and its plan, every horizon tried at most once and
    none at or below ``lo``, two solves for a guess of N* or N* - 1 (one when ``lo`` is
    N* - 1) and at most ``2 ceil(log2 e) + 3`` for a guess off by ``e``; beyond
    ``max_horizon``, infeasible."""
    planner, _ = planner_for(hiwin, design=design)
    planner.max_horizon = 80
    for n_star in range(1, 61):
        for lo in (0, n_star // 2 - 1):
            lo = max(lo, 0)
            for guess in range(lo + 1, 71):
                ask = _Monotone(n_star)
                best, why, hi = planner._gallop(ask, lo, guess)
                assert (best, why, hi) == (n_star, "", n_star), (n_star, lo, guess)
                assert len(set(ask.calls)) == len(ask.calls) and min(ask.calls) > lo
                e = abs(guess - n_star)
                if guess == n_star:
                    assert len(ask.calls) == (1 if n_star - 1 <= lo else 2)
                elif guess == n_star - 1:
                    assert len(ask.calls) == 2
                else:
                    assert len(ask.calls) <= 2 * math.ceil(math.log2(e + 1)) + 3, \
                        (n_star, lo, guess, ask.calls)
    ask = _Monotone(200)
    assert planner._gallop(ask, 0, 30) == (None, "infeasible", None)
    assert max(ask.calls) == 80
    failed = lambda N: ("failed: daqp exit flag -3", None)  # noqa: E731
    assert planner._gallop(failed, 0, 30) == (None, "failed: daqp exit flag -3", None)


def _mid_move_replans(planner, hiwin, seeds=((5, 0.1), (6, 0.2), (7, 0.3)), targets=12):
    """The (start, target) of every replan with a search of seeded runs whose targets
    change every 0.1-0.3 s (most of them mid-move), from a run of ``planner``."""
    g, T = planner.grid, hiwin.outer.period
    out = []
    for seed, dwell in seeds:
        per = int(round(dwell / T))
        goals = np.random.default_rng(seed).uniform(g.lower[2], g.upper[2], targets)
        planner.reset()
        rp = Replanner(planner, T)
        rp.start(g.rest_state(0.0), float(goals[0]))
        for k in range(1, targets * per):
            tgt = float(goals[k // per])
            x_next = rp.propagate(rp.x_r, rp.segment.u)
            reuse = rp.plan is not None and rp.plan.target == tgt and rp.plan.feasible
            rp.advance(tgt)
            if not reuse and planner._rest_move_length(x_next, g.rest_state(tgt)) is None:
                out.append((x_next, tgt))
    return out


def test_a_search_from_the_table_keeps_every_mid_move_replan(hiwin, design, table):
    """Seeded mid-move replans (not the table's own: other seeds, other dwell times),
    each solved by a planner without a table and one with it, from the same hints: the
    same status and minimum horizon, the plan within 1e-9 u_bar, the horizon below
    infeasible by the full QP; and the table's searches need fewer solves (2.7 against 7.8
    a replan with 6000 entries, N47 session 17)."""
    plain, _ = planner_for(hiwin, design=design)
    guided, _ = planner_for(hiwin, design=design)
    guided.horizon_table = table
    driver, _ = planner_for(hiwin, design=design)
    replans = _mid_move_replans(driver, hiwin)
    assert len(replans) >= 25                          # the case this test is about
    g = plain.grid
    solves = [0, 0]
    close = 0
    for x0, tgt in replans:
        plain.reset()
        guided.reset()
        s0, s1 = plain.solves, guided.solves
        p, q = plain.solve(x0, tgt), guided.solve(x0, tgt)
        solves[0] += plain.solves - s0
        solves[1] += guided.solves - s1
        assert p.status == q.status and p.steps == q.steps, (x0, tgt)
        np.testing.assert_allclose(q.u, p.u, rtol=0, atol=1e-9 * g.budget)
        if p.feasible and p.steps > 1:
            assert plain.solve_horizon(x0, g.rest_state(tgt), p.steps - 1)[0] == "infeasible"
        close += table.predict(x0, tgt) in (p.steps - 1, p.steps)   # two solves
    assert solves[1] < 0.6 * solves[0], solves
    assert close >= 0.4 * len(replans), (close, len(replans))


def test_a_wrong_table_costs_solves_not_answers(hiwin, design, table):
    """A table whose horizons are all wrong (each entry's N* times 3, or 1) guesses far
    off, and one whose seed rows are every row (a first relaxation of all of them): the
    searches still find the minimum horizons of the planner without a table."""
    plain, _ = planner_for(hiwin, design=design)
    driver, _ = planner_for(hiwin, design=design)
    replans = _mid_move_replans(driver, hiwin, seeds=((8, 0.2),), targets=6)
    assert replans
    n_rows = plain.condensed(1).rows_per_step * plain.max_horizon
    every = np.tile(np.arange(n_rows, dtype=np.int32), len(table))
    for horizons, rows, start in (
            (3 * table.horizons, table.rows, table.row_start),
            (np.ones_like(table.horizons), table.rows, table.row_start),
            (table.horizons, every, np.arange(len(table) + 1) * n_rows)):
        wrong, _ = planner_for(hiwin, design=design)
        wrong.horizon_table = HorizonTable(theta=table.theta, horizons=horizons,
                                           scale=table.scale, rows=rows, row_start=start)
        for x0, tgt in replans:
            plain.reset()
            wrong.reset()
            p, q = plain.solve(x0, tgt), wrong.solve(x0, tgt)
            assert (p.status, p.steps) == (q.status, q.steps)
            np.testing.assert_allclose(q.u, p.u, rtol=0, atol=1e-9 * plain.grid.budget)


def test_the_table_holds_its_searches_answers_mirrored_and_scaled(hiwin, design):
    """Every entry of a table is the answer of one of the builder's searches: a replan from
    a moving start whose plan is optimal, stored as theta = x0 - x_d (mirrored to a
    non-negative position error) divided by the table's scale, with its plan's horizon and
    the rows near-active in its plan's solve.
    The mirror image of a start and target has the same features, and a table round-trips
    through its arrays."""
    planner, _ = planner_for(hiwin, design=design)
    g = planner.grid
    answers = []
    solve = planner.solve

    def recorded(x0, target, guess=None):
        plan = solve(x0, target, guess)
        if plan.status == "optimal" and planner._rest_move_length(
                np.asarray(x0), g.rest_state(target)) is None:
            answers.append((np.asarray(x0) - g.rest_state(target), plan.steps,
                            planner._active_hint.copy()))
        return plan

    planner.solve = recorded
    small = build_horizon_table(planner, 3 * NEIGHBOURS, seed=2)
    assert len(small) == 3 * NEIGHBOURS and len(answers) == 3 * NEIGHBOURS
    for i, (theta, steps, hint) in enumerate(answers):
        mirrored = theta if theta[-2] >= 0 else -theta
        np.testing.assert_allclose(small.theta[i] * small.scale, mirrored, rtol=1e-15, atol=0)
        assert small.horizons[i] == steps
        np.testing.assert_array_equal(small.rows[small.row_start[i]:small.row_start[i + 1]],
                                      hint)
        # the plan's near-active rows: within 1e-3 of a bound (scaled), at its horizon
        assert hint.size and hint.max() < planner.condensed(1).rows_per_step * steps
    raw = np.array([a if a[-2] >= 0 else -a for a, _, _ in answers])
    np.testing.assert_allclose(small.scale, raw.std(axis=0), rtol=1e-12, atol=0)
    assert np.all(small.theta[:, -2] >= 0) and np.all(small.scale > 0)
    x0, t = np.array([1e-4, -2e-3, 0.1, 0.3]), 0.2
    np.testing.assert_array_equal(small.features(x0, t), small.features(-x0, -t))
    again = HorizonTable.from_arrays(small.as_arrays())
    for x in (x0, -x0, np.array([0.0, 0.0, 0.3, -1.0])):
        (n1, r1), (n2, r2) = again.guess(x, t), small.guess(x, t)
        assert n1 == n2 == small.predict(x, t)
        np.testing.assert_array_equal(r1, r2)
        assert np.all(np.diff(r1) > 0)
    with pytest.raises(ValueError, match="row_start"):
        HorizonTable(theta=small.theta, horizons=small.horizons, scale=small.scale,
                     rows=small.rows, row_start=small.row_start[:-1])


def test_a_horizon_table_is_made_once_and_remembered(hiwin, raw_hiwin, design, tmp_path,
                                                     monkeypatch):
    """:func:`horizon_table` makes the table once per grid and size (the second call reads
    it, and a progress callback sees the entries as they are made), and ``[outer]
    horizon_table`` gives its table to the planner of a run (:func:`planner_for` with
    ``horizon_guesses``, the API's ``TwoLoop``), not to others."""
    monkeypatch.setenv("FLEXBEAM_CACHE", str(tmp_path))
    planner, _ = planner_for(hiwin, design=design)
    seen = []
    first = horizon_table(planner, 2 * NEIGHBOURS, seed=3, progress=seen.append)
    assert seen == list(range(1, 2 * NEIGHBOURS + 1))
    again = horizon_table(planner, 2 * NEIGHBOURS, seed=3, progress=seen.append)
    assert len(seen) == 2 * NEIGHBOURS                 # read, not made again
    np.testing.assert_array_equal(first.horizons, again.horizons)
    raw_hiwin.setdefault("outer", {})["horizon_table"] = 2 * NEIGHBOURS
    cfg = parse_config(raw_hiwin, source="table.toml")
    assert cfg.outer.horizon_table == 2 * NEIGHBOURS
    with_table, _ = planner_for(cfg, design=design, horizon_guesses=True)
    assert with_table.horizon_table is not None
    assert len(with_table.horizon_table) == 2 * NEIGHBOURS
    assert planner_for(cfg, design=design)[0].horizon_table is None     # not a run's
    import flexbeam
    from flexbeam import TwoLoop

    assert flexbeam.horizon_table is horizon_table and flexbeam.HorizonTable is HorizonTable

    assert len(TwoLoop.from_config(cfg).planner.horizon_table) == 2 * NEIGHBOURS
    assert planner_for(hiwin, design=design, horizon_guesses=True)[0].horizon_table is None


@pytest.mark.parametrize("value", [5, -1, 0.5, 2_000_000])
def test_a_bad_horizon_table_size_is_named(raw_hiwin, value):
    raw_hiwin.setdefault("outer", {})["horizon_table"] = value
    with pytest.raises(ConfigError, match=r"outer\.horizon_table"):
        parse_config(raw_hiwin, source="bad.toml")
