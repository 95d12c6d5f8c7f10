"""Farkas certificates of infeasible horizons: sound by an independent LP, near the best margin, and what the search saves."""

import dataclasses

import numpy as np
import pytest
from scipy.optimize import linprog

from flexbeam.outer.certificate import (CERTIFICATE_MARGIN, InfeasibilityCertificate,
                                        infeasibility_certificate, mirror_map)
from flexbeam.outer.horizon_table import HorizonTable
from flexbeam.outer.setup import planner_for

# the horizon table's tests' design and 600-entry table (seed 1), and their mid-move replans
from test_outer_horizon_table import _mid_move_replans, design, table  # noqa: F401


@pytest.fixture(scope="module")
def planner(hiwin, design):
    return planner_for(hiwin, design=design)[0]


@pytest.fixture(scope="module")
def replans(hiwin, design):
    driver, _ = planner_for(hiwin, design=design)
    return _mid_move_replans(driver, hiwin, seeds=((11, 0.1), (12, 0.2), (13, 0.3)))


def _scaled(planner, x0, xd, N):
    """The horizon-N problem as the planner's solves scale it."""
    R, lo, hi, T, t_lo, _, scale = planner.horizon_problem(x0, xd, N)
    tscale = 1.0 / np.maximum(np.abs(T).max(axis=1), 1e-300)
    return R * scale[:, None], lo * scale, hi * scale, T * tscale[:, None], t_lo * tscale


def _highs_feasible(planner, x0, xd, N) -> bool:
    """Whether horizon N has a plan, by HiGHS on every row (not DAQP, not the rows of row
    generation): the independent answer."""
    A, lo, hi, T, t = _scaled(planner, x0, xd, N)
    res = linprog(np.zeros(N), A_ub=np.vstack([A, -A]), b_ub=np.r_[hi, -lo], A_eq=T, b_eq=t,
                  bounds=(-planner.grid.budget, planner.grid.budget), method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


def _least_violation(planner, x0, xd, N) -> float:
    """The phase-1 optimum s* (the least uniform violation of the scaled rows, the box
    kept) by HiGHS on every row."""
    A, lo, hi, T, t = _scaled(planner, x0, xd, N)
    one = np.ones((len(lo), 1))
    onet = np.ones((len(t), 1))
    A_ub = np.block([[A, -one], [-A, -one], [T, -onet], [-T, -onet]])
    b_ub = np.r_[hi, -lo, t, -t]
    c = np.zeros(N + 1)
    c[-1] = 1.0
    ub = planner.grid.budget
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(-ub, ub)] * N + [(None, None)],
                  method="highs")
    assert res.status == 0, res.message
    return float(res.x[-1])


def test_a_certificate_is_made_for_an_infeasible_horizon_only(planner, replans):
    """At seeded mid-move starts: the horizon below the minimum gets a certificate whose
    value at its own start is its margin, at most the least uniform violation s* of every
    row by HiGHS (a certificate bounds it: every input sequence violates some row by
    phi) and at least 0.9 of it (the phase-1 LP's multipliers: nearly the best margin);
    the minimum horizon, which has a plan, gets none."""
    g = planner.grid
    checked = 0
    for x0, tgt in replans[::3]:
        xd = g.rest_state(tgt)
        plan = planner.solve(x0, tgt)
        if not plan.feasible or plan.steps < 2:
            continue
        N = plan.steps
        assert infeasibility_certificate(planner, x0, xd, N, planner._active_hint) is None
        cert = infeasibility_certificate(planner, x0, xd, N - 1, planner._active_hint)
        assert isinstance(cert, InfeasibilityCertificate) and cert.horizon == N - 1
        assert cert.margin > 0 and cert.value(x0, xd) == pytest.approx(cert.margin, abs=1e-15)
        s = _least_violation(planner, x0, xd, N - 1)
        assert cert.margin <= s + 1e-9, (cert.margin, s)
        assert cert.margin >= 0.9 * s - CERTIFICATE_MARGIN * 10, (cert.margin, s)
        np.testing.assert_array_equal(cert.coefficients, np.r_[cert.c0, cert.cx, cert.cd])
        checked += 1
    assert checked >= 10


def test_what_a_certificate_proves_highs_finds_infeasible(planner, table, replans):
    """Every horizon the table's certificates prove infeasible (directly or mirrored), at
    seeded mid-move starts that are not the table's and at starts moved to where a
    certificate is barely positive (its value 1e-6, the weakest proofs): HiGHS on every
    row finds no plan there. The proofs are no bound: at most the horizon below the
    minimum, and exactly it at a good share of the starts."""
    g = planner.grid
    rng = np.random.default_rng(0)
    exact = mirrored_only = 0
    for x0, tgt in replans:
        xd = g.rest_state(tgt)
        proven = table.proven_infeasible(x0, xd)
        plan = planner.solve(x0, tgt)
        assert proven <= plan.steps - 1
        if proven:
            assert not _highs_feasible(planner, x0, xd, proven)
            exact += proven == plan.steps - 1
            plain = dataclasses.replace(table, mirror=float("nan"))
            mirrored_only += plain.proven_infeasible(x0, xd) < proven
    assert exact >= 0.3 * len(replans), (exact, len(replans))
    assert mirrored_only >= 1                      # the mirror's proofs are checked too
    # the edge of a certificate's half-space: phi = 1e-6 along a random direction of x0
    idx = rng.choice(np.flatnonzero(table.certified > 0), 30, replace=False)
    for i in idx:
        x0 = table.theta[i] * table.scale
        coef = table.certificates[i]
        tgt = float(rng.uniform(0.1, 0.3))
        xd = g.rest_state(tgt)
        x0 = x0 + xd                                # a start of that theta, at the target
        d = rng.standard_normal(g.n) * table.scale
        slope = coef[1:1 + g.n] @ d
        if abs(slope) < 1e-12:
            continue
        phi = coef @ np.r_[1.0, x0, xd]
        x1 = x0 + (1e-6 - phi) / slope * d
        if coef @ np.r_[1.0, x1, xd] > 0:
            assert not _highs_feasible(planner, x1, xd, int(table.certified[i]))


def test_the_search_solves_no_proven_horizon_and_fewer_in_all(hiwin, design, table,
                                                              replans):
    """A planner with the table's certificates and one with the same table without them,
    from the same hints: the same statuses and horizons, the plans within 1e-9 u_bar, no
    horizon at or below the proven one solved, and fewer solves in all."""
    plain, _ = planner_for(hiwin, design=design)
    plain.horizon_table = dataclasses.replace(table, certificates=None, certified=None)
    cert, _ = planner_for(hiwin, design=design)
    cert.horizon_table = table
    solved = []
    ask = cert.solve_horizon

    def spy(x0, xd, N, *a, **k):
        solved.append(N)
        return ask(x0, xd, N, *a, **k)

    cert.solve_horizon = spy
    g = cert.grid
    n = [0, 0]
    for x0, tgt in replans:
        plain.reset()
        cert.reset()
        solved.clear()
        s0, s1 = plain.solves, cert.solves
        p = plain.solve(x0, tgt)
        q = cert.solve(x0, tgt)
        n[0] += plain.solves - s0
        n[1] += len(solved)
        assert (p.status, p.steps) == (q.status, q.steps)
        np.testing.assert_allclose(q.u, p.u, rtol=0, atol=1e-9 * g.budget)
        proven = table.proven_infeasible(x0, g.rest_state(tgt))
        assert all(N > proven for N in solved), (proven, solved)
    assert n[1] < 0.8 * n[0], n


def test_the_mirror_map_of_x_prime(planner, hiwin, design):
    """The map x -> -x + c e_p (c the sum of the base position's bounds) maps X' onto
    itself on the HIWIN grid (defect at rounding level), and a start and its mirror image
    have the same minimum horizon; a grid whose bounds are not symmetric has no map."""
    g = planner.grid
    c, defect = mirror_map(g)
    assert c == g.lower[2] + g.upper[2] and 0 <= defect <= 1e-15
    x0, tgt = np.array([2e-4, -5e-3, 0.12, 0.25]), 0.3
    m0 = -x0
    m0[2] += c
    a, b = planner.solve(x0, tgt), planner.solve(m0, c - tgt)
    assert a.feasible and (a.status, a.steps) == (b.status, b.steps)
    np.testing.assert_allclose(b.u, -a.u, rtol=0, atol=1e-9 * g.budget)
    lop = dataclasses.replace(g, lower=g.lower * np.array([1.0, 0.5, 1.0, 1.0]))
    assert mirror_map(lop) is None


def test_a_table_keeps_its_certificates_through_its_arrays(table, replans, planner, hiwin,
                                                          design):
    """The certificates round-trip through the table's arrays (the cache's form), a table
    of the earlier form (no certificates) still loads and proves nothing, mismatched
    certificate arrays are refused, and so is a table of certificates made on another grid
    (or of no known grid) by a planner."""
    g = planner.grid
    again = HorizonTable.from_arrays(table.as_arrays())
    old = {k: v for k, v in table.as_arrays().items()
           if k not in ("certificates", "certified", "mirror")}
    older = HorizonTable.from_arrays(old)
    assert older.certificates is None
    for x0, tgt in replans[:20]:
        xd = g.rest_state(tgt)
        assert again.proven_infeasible(x0, xd) == table.proven_infeasible(x0, xd)
        assert older.proven_infeasible(x0, xd) == 0
    with pytest.raises(ValueError, match="certificates"):
        dataclasses.replace(table, certified=None)
    with pytest.raises(ValueError, match="certificates"):
        dataclasses.replace(table, certificates=table.certificates[:, :-1])
    # a table's certificates hold on its own grid only: another grid's planner refuses it
    assert again.grid == table.grid and len(table.grid) == 64
    other, _ = planner_for(hiwin, design=design, sample_period=2 * g.Ts)
    with pytest.raises(ValueError, match="horizon_table: its certificates were made on "
                                         "another grid"):
        other.horizon_table = table
    other.horizon_table = older                     # guesses only: no proofs to misapply
    with pytest.raises(ValueError, match="another grid"):
        planner_for(hiwin, design=design)[0].horizon_table = dataclasses.replace(table,
                                                                                 grid="")
    import flexbeam

    assert flexbeam.infeasibility_certificate is infeasibility_certificate
    assert flexbeam.InfeasibilityCertificate is InfeasibilityCertificate
