"""The complete explicit law by facet exploration: every feasible parameter located, exactly."""

from dataclasses import replace

import numpy as np
import pytest

from flexbeam import runtime
from flexbeam.outer.law import ExplicitLaw, law_dependencies
from flexbeam.outer.mpqp import _prune
from flexbeam.outer.law_check import check_explicit_law
from flexbeam.outer.partition import build_complete_law, parameter_box
from flexbeam.outer.setup import planner_for
from flexbeam.outer.timeoptimal import PlanStatus


def _reduced(cfg, max_horizon):
    """The HIWIN planner on its outer grid with a short horizon: F_N is then a small set
    around the rest state whose complete partition has few regions."""
    cfg = replace(cfg, outer=replace(cfg.outer, max_horizon=max_horizon))
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    return planner


@pytest.fixture(scope="module")
def short(hiwin):
    planner = _reduced(hiwin, 5)
    law = build_complete_law(planner, seed=3)
    return planner, law


def _points(law, count, rng):
    """Parameters in and around the law's feasible set: half are convex combinations of two
    points of two random regions (in F_N, which is convex, so they must be located), half are
    region vertices moved by a random step (on both sides of the boundaries)."""
    verts = [_prune(r.A, r.b, law.lower, law.upper)[4] for r in law.regions]
    half = 0.5 * (law.upper - law.lower)
    out = []
    for k in range(count):
        i, j = rng.integers(len(verts), size=2)
        a = rng.dirichlet(np.ones(len(verts[i]))) @ verts[i]
        if k % 2 == 0:
            b = rng.dirichlet(np.ones(len(verts[j]))) @ verts[j]
            out.append(a + rng.uniform() * (b - a))
        else:
            v = verts[i][rng.integers(len(verts[i]))]
            out.append(v + 1e-4 * half * rng.standard_normal(len(v)) * rng.uniform())
    return np.clip(out, law.lower, law.upper)


def _compare(planner, law, count, seed):
    """The C point location against the online planner at :func:`_points`, target mid-way in
    X'. Returns (feasible, outside, max deviation, horizon mismatches, located where the
    online problem has no plan)."""
    rng = np.random.default_rng(seed)
    c = runtime.PwaLaw(law.flat())
    target = 0.2
    feasible = outside = wrong = located_infeasible = 0
    dev = 0.0
    for theta in _points(law, count, rng):
        x = theta.copy()
        x[2] += target
        u, region, _ = c.evaluate(x, target)
        planner.reset()
        plan = planner.solve(x, target)
        if plan.status not in (PlanStatus.OPTIMAL, PlanStatus.AT_TARGET):
            located_infeasible += region >= 0
            continue
        feasible += 1
        if region < 0:
            outside += 1
            continue
        dev = max(dev, abs(u - (plan.u[0] if plan.steps else 0.0)))
        wrong += law.regions[region].horizon != plan.steps
    return feasible, outside, dev, wrong, located_infeasible


def test_complete_law_locates_every_feasible_point(short):
    planner, law = short
    m = law.meta
    assert m["complete"] and m["stopped"] is None and m["pending_regions"] == 0
    assert m["exploration"]["unresolved_pieces"] == 0
    assert m["regions_per_horizon"] == {4: 1, 5: 65}
    assert sum(m["regions_per_horizon"].values()) == len(law.regions)
    assert m["depends_on"] == law_dependencies(planner)
    feasible, outside, dev, wrong, extra = _compare(planner, law, 1500, seed=11)
    assert feasible > 750, feasible
    assert outside == 0 and wrong == 0, (outside, wrong)
    # points within the point location's tolerance (1e-9) outside F_5 are accepted
    assert extra <= 0.01 * 1500, extra
    assert dev <= 1e-6, dev


def test_regions_have_the_box_and_limits_of_the_sampled_builder(short):
    planner, law = short
    lower, upper = parameter_box(planner)
    np.testing.assert_array_equal(law.lower, lower)
    np.testing.assert_array_equal(law.upper, upper)
    g = planner.grid
    assert law.sample_period == g.Ts and law.budget == g.budget
    assert (law.base_lower, law.base_upper) == (g.lower[2], g.upper[2])
    for r in law.regions:
        assert r.base_lo <= r.base_hi and r.travel_lo <= 0.0 <= r.travel_hi
        # unit rows in the normalised parameter z = (theta - mid) / half
        assert np.allclose(np.linalg.norm(r.A * (0.5 * (upper - lower)), axis=1), 1.0)


def test_check_explicit_law_and_file_round_trip(short, tmp_path):
    """``flexbeam explicit check``'s measure, on the law restricted to the bounding box of
    its regions (F_5 fills about 1 % of that box, and almost none of the full box)."""
    planner, law = short
    lo = np.min([r.box_lo for r in law.regions], axis=0)
    hi = np.max([r.box_hi for r in law.regions], axis=0)
    small = ExplicitLaw(regions=law.regions, lower=lo, upper=hi, sample_period=law.sample_period,
                        budget=law.budget, base_lower=law.base_lower,
                        base_upper=law.base_upper, meta=law.meta)
    res = check_explicit_law(small, planner, samples=1500, seed=5)
    assert res.feasible >= 5, res
    assert res.outside == 0 and res.max_deviation <= 1e-6 and res.same_time == 1.0, res
    assert res.not_in_partition == res.refused_base_limits == 0
    again = ExplicitLaw.load(law.save(tmp_path / "complete.npz"))
    assert len(again.regions) == len(law.regions)
    rng = np.random.default_rng(2)
    for r in law.regions[::7]:
        theta = np.mean([r.box_lo, r.box_hi], axis=0) + 1e-9 * rng.standard_normal(4)
        assert again.evaluate(theta, 0.2) == law.evaluate(theta, 0.2)


def test_budget_stops_the_build(hiwin):
    planner = _reduced(hiwin, 5)
    law = build_complete_law(planner, max_regions=10, seed=3)
    assert len(law.regions) == 10
    assert law.meta["complete"] is False and law.meta["stopped"] == "max_regions"
    assert law.meta["pending_regions"] > 0
    with pytest.raises(ValueError, match="max_regions"):
        build_complete_law(planner, max_regions=0)


@pytest.mark.slow
def test_build_is_seeded_and_seeds_change_only_the_order(short):
    """The same seed gives the same law; extra seeds (uniform samples) give the same set of
    regions: the exploration, not the samples, makes the law complete."""
    planner, a = short
    b = build_complete_law(planner, seed=3)
    c = build_complete_law(planner, seed=5, samples=30)
    assert [r.active for r in a.regions] == [r.active for r in b.regions]
    assert c.meta["complete"]
    key = lambda law: sorted((r.horizon, r.active) for r in law.regions)
    assert key(a) == key(c)


def test_complete_law_on_a_declared_box_of_the_full_problem(hiwin):
    """The default config (max_horizon 400) on the box of X' scaled by 1 % around the rest
    state: the exploration ends (complete) and every feasible sampled point of the relaxed
    problem is located (the survey), with the online planner's input."""
    from flexbeam.outer.partition import survey_box

    planner, _ = planner_for(hiwin, sample_period=hiwin.outer.period)
    law = build_complete_law(planner, box_scale=0.01, seed=0)
    assert law.meta["complete"] and law.meta["exploration"]["unresolved_pieces"] == 0
    lower, upper = parameter_box(planner)
    np.testing.assert_allclose(law.upper, 0.01 * upper)
    sv = survey_box(law, planner, 150, seed=9)
    assert sv.feasible >= 100 and sv.located == sv.feasible, sv
    res = check_explicit_law(law, planner, samples=150, seed=9)
    assert res.not_in_partition == 0 and res.max_deviation <= 1e-6 and res.same_time == 1.0
    with pytest.raises(ValueError, match="box_scale"):
        build_complete_law(planner, box_scale=0.0)


def test_replanner_serves_every_period_from_the_complete_law(short):
    """The replanner test of the issue: on moves the short horizon can make (1 mm in 5 steps),
    the complete law serves every period that needs a plan, with the online planner's inputs;
    a law that always answers "outside" fails the same assertion (it serves none)."""
    from flexbeam.outer.replanner import Replanner

    planner, law = short
    never = ExplicitLaw(regions=[], lower=law.lower, upper=law.upper,
                        sample_period=law.sample_period, budget=law.budget,
                        base_lower=law.base_lower, base_upper=law.base_upper, meta=law.meta)

    def run(lw):
        served, needed = 0, 0
        for a, b in ((0.1, 0.101), (0.101, 0.1), (0.3, 0.3005)):
            r = Replanner(planner, planner.grid.Ts, law=lw)
            online = Replanner(planner, planner.grid.Ts)
            r.start(planner.grid.rest_state(a), b)
            online.start(planner.grid.rest_state(a), b)
            for _ in range(8):
                np.testing.assert_allclose(r.advance(b).u, online.advance(b).u, atol=1e-6)
            s = r.explicit_summary
            served += s["served"]
            needed += s["served"] + s["fell_back"]
        return served, needed

    served, needed = run(law)
    assert needed >= 12 and served == needed, (served, needed)
    served, needed = run(never)
    assert needed >= 12 and served == 0


@pytest.mark.slow
def test_demo_move_is_served_where_the_sampled_builder_falls_back(hiwin):
    """The grid states of the demo move 0 -> 0.4 -> 0 as seeds, a build cut at 100 regions:
    every period of the move is served by the law, with the online planner's inputs (the
    sampled builder misses 4 of these states)."""
    from flexbeam.outer.replanner import Replanner

    planner, _ = planner_for(hiwin, sample_period=hiwin.outer.period)
    law = build_complete_law(planner, moves_between=(0.0, 0.4), max_regions=100, seed=0)
    assert law.meta["stopped"] == "max_regions"
    for a, b in ((0.0, 0.4), (0.4, 0.0)):
        r = Replanner(planner, hiwin.outer.period, law=law)
        online = Replanner(planner, hiwin.outer.period)
        r.start(planner.grid.rest_state(a), b)
        online.start(planner.grid.rest_state(a), b)
        for _ in range(60):
            np.testing.assert_allclose(r.advance(b).u, online.advance(b).u, atol=1e-6)
        s = r.explicit_summary
        assert s["fell_back"] == 0 and s["served"] >= 20, s


def test_cli_build_complete(tmp_path):
    """`explicit build --complete` reports the partition, the time and memory and the survey
    of the box; `explicit check` reads the law; bad options exit 2 naming the option."""
    import json
    import subprocess
    import sys

    from conftest import CONFIGS

    out = tmp_path / "complete.npz"
    cli = [sys.executable, "-m", "flexbeam.cli", "explicit"]
    r = subprocess.run(cli + ["build", str(CONFIGS / "hiwin-switching.toml"), "--complete",
                              "--box-scale", "0.01", "--survey", "20", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "partition: complete" in r.stdout and "peak memory" in r.stdout
    assert "box (20 seeded samples): 20 feasible (20 located)" in r.stdout, r.stdout
    r = subprocess.run(cli + ["check", str(out), "--samples", "30", "--seed", "4", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["not_in_partition"] == 0 and d["max_deviation"] <= 1e-6
    assert d["not_in_partition"] + d["refused_base_limits"] == d["outside"]
    r = subprocess.run(cli + ["build", str(CONFIGS / "hiwin-switching.toml"), "--complete",
                              "--box-scale", "1.5", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "--box-scale = 1.5" in r.stderr
