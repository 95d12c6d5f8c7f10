"""The fastest tuning of ZV, ZVD and the jerk-limited move inside X: search, time scaling, cache."""

import numpy as np
import pytest

from flexbeam.baselines.fastest import (SCALE_RTOL, _nominal_run, fastest_tuning,
                                        largest_feasible_scale, moves_of, scaled_controller)
from flexbeam.baselines.profiles import jerk_limited, trapezoid
from flexbeam.config import parse_config
from flexbeam.inner.design import design_inner
from flexbeam.simulation import parse_disturbance, parse_target
from flexbeam.simulation.run import simulate_baseline


def test_search_brackets_a_known_threshold():
    calls = []

    def feasible(s):
        calls.append(s)
        return s <= 0.6137

    lo, hi = largest_feasible_scale(feasible, 1.025)
    assert lo <= 0.6137 < hi and hi / lo <= 1 + SCALE_RTOL
    # a grid of ratio 1/sqrt(2) then a bisection of a sqrt(2) cell down to 1 %: about 8 + 2 calls
    assert len(calls) <= 12
    assert largest_feasible_scale(lambda s: True, 1.025) == (1.025, None)
    lo, hi = largest_feasible_scale(lambda s: False, 1.025)
    assert lo == 0.0 and hi < 1.025 / 32 / 0.7
    with pytest.raises(ValueError, match="ratio"):
        largest_feasible_scale(feasible, 1.0, ratio=1.5)


def test_search_finds_the_top_feasible_band_of_a_non_monotone_predicate():
    """Documented behaviour: a feasible island above an infeasible grid point is not seen,
    the boundary below the first feasible grid point from the top is."""
    lo, hi = largest_feasible_scale(lambda s: s < 0.3 or 0.8 < s < 0.82, 1.0)
    assert lo < 0.3 <= hi


def test_scaled_limits_play_the_configured_move_faster():
    """Limits (s v, s^2 a, s^3 j) give the configured profile in time s t: closed form for the
    trapezoid (duration T0 / s), Ruckig's time-optimal jerk-limited move checked the same way."""
    for s in (0.47, 0.83):
        for make, lim in ((lambda v, a, j: trapezoid(0.0, 0.4, 0.0, v, a), (2.0, 14.0, None)),
                          (lambda v, a, j: jerk_limited(0.0, 0.4, 0.0, v, a, j),
                           (2.0, 14.0, 500.0))):
            v, a, j = lim
            ref = make(v, a, j)
            fast = make(s * v, s * s * a, None if j is None else s ** 3 * j)
            assert fast.duration == pytest.approx(ref.duration / s, rel=1e-6)
            for t in np.linspace(0, fast.duration, 37):
                p, dp, ddp = fast(t)
                q, dq, ddq = ref(s * t)
                assert p == pytest.approx(q, abs=1e-6)
                assert dp == pytest.approx(s * dq, abs=1e-5)
    c = scaled_controller("ruckig", 0.5)
    assert (c.vmax, c.amax, c.jmax) == (1.0, 3.5, 62.5) and c.name == "ruckig_fastest"
    with pytest.raises(ValueError, match="baseline = 'c3'"):
        scaled_controller("c3", 0.5)
    with pytest.raises(ValueError, match="scale = 0"):
        scaled_controller("zv", 0)


def test_moves_of_a_target_form_one_chain():
    dt = 1e-3
    assert moves_of(parse_target("square:0,0.4@15"), 60.0, dt) == [(0.0, 0.4), (0.4, 0.0)]
    assert moves_of(parse_target("square:0.1,0.3@2"), 10.0, dt) == [(0.0, 0.3), (0.3, 0.1),
                                                                   (0.1, 0.3)]
    assert moves_of(parse_target("step:0.2"), 1.0, dt) == [(0.0, 0.2)]
    assert moves_of(parse_target("0"), 1.0, dt) == []


def test_moves_of_on_the_targets_array_equal_the_per_sample_calls():
    """With the target's ``samples`` the moves are read off one array: the same list as
    calling the target at every sample (a plain function wrapping it has no ``samples``)."""
    for spec, duration, dt, start in (("square:0,0.4@15", 60.0, 2e-4, 0.0),
                                      ("square:0.1,0.3@0.7", 10.0, 1e-3, 0.3),
                                      ("square:0.05,0.35@0.0333", 3.0, 2e-4, 0.05),
                                      ("step:0.2", 1.0, 1e-3, 0.2), ("0.25", 1.0, 1e-3, 0.0)):
        target = parse_target(spec)
        assert hasattr(target, "samples")
        want = moves_of(lambda t, f=target: f(t), duration, dt, start)
        got = moves_of(target, duration, dt, start)
        assert got == want and all(type(a) is float and type(b) is float for a, b in got)
    assert moves_of(parse_target("square:0.1,0.3@0.7"), 10.0, 1e-3, 0.3)[0] == (0.3, 0.1)


@pytest.fixture(scope="module")
def zvd_fastest(hiwin, tmp_path_factory):
    cache = tmp_path_factory.mktemp("fastest-cache")
    design = design_inner(hiwin)
    return fastest_tuning(hiwin, "zvd", [(0.0, 0.4)], design=design, cache_dir=cache), design, cache


def _outside_x(cfg, design, scale, duration):
    """Samples outside X of the tuned ZVD on one move, through the public simulate path (an
    independent harness from the search's chained runs)."""
    from flexbeam.analysis.metrics import run_metrics

    r = simulate_baseline(cfg, scaled_controller("zvd", scale), duration=duration,
                          target=parse_target("step:0.4"),
                          disturbance=parse_disturbance("none", cfg.disturbance_bound),
                          design=design)
    return sum(run_metrics(r, cfg)["violations"].values())


def test_fastest_zvd_keeps_x_and_one_percent_faster_does_not(hiwin, zvd_fastest):
    ft, design, _ = zvd_fastest
    assert ft.feasible and 0 < ft.scale < 1 and not ft.cached and ft.evaluations > 3
    assert ft.infeasible_scale / ft.scale <= 1 + SCALE_RTOL
    assert ft.limited_by == "tip_deflection_rate"       # the configured ZVD exceeds 0.08 m/s
    horizon = ft.move_time + 1.0
    assert _outside_x(hiwin, design, 1.0, horizon) > 0
    assert _outside_x(hiwin, design, ft.scale, horizon) == 0
    assert _outside_x(hiwin, design, ft.infeasible_scale, horizon) > 0
    assert ft.limits["vmax"] == pytest.approx(2.0 * ft.scale)
    assert ft.limits["amax"] == pytest.approx(14.0 * ft.scale ** 2)
    assert max(ft.peaks.values()) <= 1.0
    assert ft.settling_time is not None and ft.settling_time < ft.move_time + 1.0


def test_fastest_is_cached_by_the_config_values(hiwin, raw_hiwin, zvd_fastest):
    ft, design, cache = zvd_fastest
    again = fastest_tuning(hiwin, "zvd", [(0.0, 0.4)], design=design, cache_dir=cache)
    assert again.cached and again.evaluations == 0 and again.scale == ft.scale
    assert len(list(cache.iterdir())) == 1
    (next(cache.iterdir())).write_text("{not json")              # a damaged entry: searched again
    fresh = fastest_tuning(hiwin, "zvd", [(0.0, 0.4)], design=design, cache_dir=cache)
    assert not fresh.cached and fresh.scale == ft.scale
    raw_hiwin["constraints"]["tip_deflection_rate"] = [-0.06, 0.06]
    tighter = parse_config(raw_hiwin, source="tighter")
    other = fastest_tuning(tighter, "zvd", [(0.0, 0.4)], design=design, cache_dir=cache)
    assert not other.cached and other.scale < ft.scale
    assert len(list(cache.glob("*.json"))) == 2


def test_chained_run_splits_the_moves(hiwin, zvd_fastest):
    _, design, _ = zvd_fastest
    ms = _nominal_run(hiwin, design, scaled_controller("zvd", 0.5), [(0.0, 0.4), (0.4, 0.0)])
    assert [m["target"] for m in ms] == [0.4, 0.0]
    assert ms[1]["start_time"] == pytest.approx(ms[0]["move_time"] + 1.0, abs=2e-4)


def test_bad_moves_are_refused(hiwin):
    with pytest.raises(ValueError, match="moves = "):
        fastest_tuning(hiwin, "zv", [], cache=False)
    with pytest.raises(ValueError, match="each move starting where"):
        fastest_tuning(hiwin, "zv", [(0.0, 0.4), (0.1, 0.0)], cache=False)
    with pytest.raises(ValueError, match="baseline = 'c2'"):
        fastest_tuning(hiwin, "c2", [(0.0, 0.4)], cache=False)
