"""The explicit law (29): exact regions, C point location, agreement with the online planner."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import CONFIGS, slow_scale
from flexbeam import runtime
from flexbeam.outer.explicit import ExplicitLaw, base_limits_hold, build_explicit_law
from flexbeam.outer.replanner import Replanner
from flexbeam.outer.setup import planner_for


@pytest.fixture(scope="module")
def setup(hiwin):
    planner, design = planner_for(hiwin, sample_period=0.02)
    law = build_explicit_law(planner, samples=60, trajectory_moves=6, seed=7, progress=False)
    return planner, law


def _queries(planner, law, rng, count):
    """Rows (x_r, p_ed): half along minimum-time moves, half uniform in the box."""
    g = planner.grid
    out = []
    while len(out) < count // 2:
        a, b = rng.uniform(g.lower[2], g.upper[2], 2)
        plan = planner.solve(g.rest_state(a), b)
        out += [np.r_[x, b] for x in plan.x[:-1]]
    while len(out) < count:
        q = rng.uniform(law.lower, law.upper)
        b = rng.uniform(g.lower[2], g.upper[2])
        q[2] += b
        out.append(np.r_[q, b])
    return np.array(out[:count])


def test_regions_are_exact_at_their_chebyshev_points(setup):
    planner, law = setup
    assert len(law.regions) > 20
    for r in law.regions[:15]:
        # a point well inside: average of the box corners pulled into the region by LP
        from scipy.optimize import linprog
        p = law.parameters
        nb = np.linalg.norm(r.A, axis=1)
        res = linprog(np.r_[np.zeros(p), -1.0], A_ub=np.hstack([r.A, nb[:, None]]), b_ub=r.b,
                      bounds=list(zip(law.lower, law.upper)) + [(0, None)], method="highs")
        theta = res.x[:p]
        target = 0.2
        x = theta.copy()
        x[2] += target
        plan = planner.solve(x, target, guess=r.horizon)
        ok = base_limits_hold(r, x[2], target, law.base_lower, law.base_upper)
        if ok and plan.steps == r.horizon:     # the region's horizon is the minimum here
            assert abs(plan.u[0] - (r.f @ theta + r.g)) < 1e-6


def test_c_point_location_agrees_with_online_planner(setup):
    planner, law = setup
    rng = np.random.default_rng(42)
    count = max(1000, int(10_000 * slow_scale()))
    Q = _queries(planner, law, rng, count)
    c = runtime.PwaLaw(law.flat())
    located = outside = agree = same_time = 0
    for theta in Q:
        u, region, status = c.evaluate(theta[:-1], theta[-1])
        assert np.isfinite(u)
        u_py, region_py = law.evaluate(theta[:-1], theta[-1])
        assert region == region_py and (region < 0 or abs(u - u_py) <= 1e-12 * (1 + abs(u)))
        if region < 0:
            assert status == 8
            outside += 1
            continue
        located += 1
        if located > 400:                      # the online check is the slow part
            continue
        plan = planner.solve(theta[:-1], theta[-1], guess=law.regions[region].horizon)
        if abs(plan.u[0] - u) <= 1e-6:
            agree += 1
        else:
            # several optima of the min-time problem: the law's input must still reach the
            # target in the same minimum time
            x1 = planner.grid.Ad @ theta[:-1] + planner.grid.Bd * u
            rest = planner.solve(x1, theta[-1], guess=plan.steps - 1)
            same_time += rest.feasible and rest.steps == plan.steps - 1
    checked = min(located, 400)
    assert located > 50
    assert agree + same_time >= 0.98 * checked, (agree, same_time, checked)


def test_nonfinite_and_outside_box(setup):
    _, law = setup
    c = runtime.PwaLaw(law.flat())
    u, region, status = c.evaluate(np.full(law.parameters, np.nan), 0.2)
    assert (u, region, status) == (0.0, -1, 2)
    u, region, status = c.evaluate(law.upper + 1, 0.0)
    assert (u, region, status) == (0.0, -1, 8)


def test_save_load_round_trip_and_version(setup, tmp_path):
    _, law = setup
    p = law.save(tmp_path / "law.npz")
    again = ExplicitLaw.load(p)
    assert len(again.regions) == len(law.regions) and again.storage_bytes() == law.storage_bytes()
    rng = np.random.default_rng(1)
    for theta in rng.uniform(law.lower, law.upper, (200, law.parameters)):
        assert again.evaluate(theta, 0.2) == law.evaluate(theta, 0.2)
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.frombuffer(json.dumps({"format_version": 99}).encode(), np.uint8))
    with pytest.raises(ValueError, match="format_version = 99"):
        ExplicitLaw.load(bad)


@pytest.fixture(scope="module")
def demo_law(hiwin):
    """A law of the demo move alone (its grid states), built in seconds."""
    planner, _ = planner_for(hiwin, sample_period=0.02)
    law = build_explicit_law(planner, samples=0, trajectory_moves=0, moves_between=(0.0, 0.4),
                             seed=1, progress=False)
    return planner, law


def test_replanner_with_explicit_law(demo_law):
    """The law serves the periods of the move it was built for (a law that always answers
    "outside" fails this), and its inputs are the online planner's. The sampled builder finds
    no region at 4 of the move's grid states (their active sets are degenerate for it; issue
    13's complete partition is to close this), where the online planner serves."""
    planner, law = demo_law
    r = Replanner(planner, 0.02, law=law)
    online = Replanner(planner, 0.02)
    r.start(planner.grid.rest_state(0.0), 0.4)
    online.start(planner.grid.rest_state(0.0), 0.4)
    moving = 0
    for _ in range(60):
        seg = r.advance(0.4)
        ref = online.advance(0.4)
        assert np.all(np.isfinite(seg.u)) and np.max(np.abs(seg.u)) <= planner.grid.budget + 1e-9
        np.testing.assert_allclose(seg.u, ref.u, atol=1e-9)
        moving += bool(np.any(ref.u != 0))
    np.testing.assert_allclose(seg.x_start, planner.grid.rest_state(0.4), atol=1e-6)
    s = r.explicit_summary
    assert moving > 20 and s["served"] >= 0.9 * s["periods"] and s["fell_back"] <= 4, s
    assert set(s["fallback_reasons"]) <= {"the point lies outside the explicit law's partition"}
    empty = ExplicitLaw(regions=[], lower=law.lower, upper=law.upper,
                        sample_period=law.sample_period, budget=law.budget,
                        base_lower=law.base_lower, base_upper=law.base_upper, meta=law.meta)
    r = Replanner(planner, 0.02, law=empty)
    r.start(planner.grid.rest_state(0.0), 0.4)
    for _ in range(60):
        r.advance(0.4)
    assert r.explicit_summary["served"] == 0 and r.explicit_summary["fell_back"] > 20


def test_closed_loop_from_the_law_equals_the_online_planner(demo_law, hiwin):
    """`simulate --law`: C1 from the law and from the online planner on the same grid give the
    same u_r (the law is exact) and the same run; the result says the law served the move."""
    from flexbeam.simulation.closed_loop import simulate_c1
    from flexbeam.simulation.disturbance import Disturbance

    planner, law = demo_law
    kw = dict(duration=1.0, target=lambda t: 0.4, disturbance=Disturbance("constant", 1.0))
    a = simulate_c1(hiwin, law=law, **kw)
    b = simulate_c1(hiwin, planner=planner, **kw)
    np.testing.assert_allclose(a.log["u_r"], b.log["u_r"], atol=1e-9)
    np.testing.assert_allclose(a.log["u"], b.log["u"], atol=1e-6)
    e = a.explicit
    assert e["served"] + e["at_rest"] + e["fell_back"] == e["periods"] == 50
    assert e["served"] >= 45 and e["fell_back"] <= 4 and b.explicit is None


def test_loss_of_time_optimality_of_the_20ms_grid(hiwin):
    fine, _ = planner_for(hiwin, sample_period=0.005)
    coarse, _ = planner_for(hiwin, sample_period=0.02)
    t5 = fine.solve(fine.grid.rest_state(0.0), 0.4).t_f
    t20 = coarse.solve(coarse.grid.rest_state(0.0), 0.4).t_f
    assert t5 <= t20 <= 1.1 * t5            # 0.45 s vs 0.48 s: the law loses 6.7 %


def test_cli_explicit(tmp_path):
    out = tmp_path / "law.npz"
    cli = [sys.executable, "-m", "flexbeam.cli"]
    r = subprocess.run(cli + ["explicit", "build", str(CONFIGS / "hiwin-switching.toml"), "--out", str(out),
                              "--samples", "10", "--moves", "1"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "regions" in r.stdout
    r = subprocess.run(cli + ["explicit", "info", str(out), "--json"], capture_output=True,
                       text=True, timeout=60)
    d = json.loads(r.stdout)
    assert {"regions", "bytes", "parameters", "build_time_s"} <= set(d) and d["parameters"] == 4
    r = subprocess.run(cli + ["explicit", "info", str(tmp_path / "none.npz")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "not an explicit-law file" in r.stderr
    r = subprocess.run(cli + ["explicit", "check", str(out), "--samples", "20", "--seed", "2",
                              "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {"samples", "feasible", "located", "outside", "max_deviation", "same_time"} <= set(d)
    assert d["samples"] == 20 and d["located"] + d["outside"] == d["feasible"]
    assert d["max_deviation"] <= 1e-6
    r = subprocess.run(cli + ["simulate", str(CONFIGS / "hiwin-switching.toml"), "--controller", "c1",
                              "--duration", "1", "--target", "0.4", "--law", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "explicit law: served" in r.stdout, r.stderr
