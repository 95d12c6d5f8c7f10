"""A campaign case's faster paths give the values of the plain ones, bit for bit (N39, session 17)."""

import math

import numpy as np
import pytest
import scipy.optimize  # noqa: F401  (the roots are computed, as in a campaign)

from flexbeam.analysis import metrics
from flexbeam.baselines import profiles
from flexbeam.config import CONSTRAINED_OUTPUTS
from flexbeam.model import beam
from flexbeam.simulation.truth import _NOISE, position_noise


# ---------------------------------------------------------------- the frequency equation's roots
def _roots_walk(mu: float, count: int) -> np.ndarray:
    """The roots as session 16 found them: a walk along the grid, Brent's method on
    :func:`frequency_function` (numpy, one point at a time)."""
    from scipy.optimize import brentq

    roots, step, lo = [], np.pi / 64, 1e-6
    f_lo = float(beam.frequency_function(lo, mu))
    while len(roots) < count:
        grid = lo + step * np.arange(1, 257)
        vals = beam.frequency_function(grid, mu)
        prev_x, prev_f = lo, f_lo
        for x, fx in zip(grid, vals):
            if fx == 0.0:
                roots.append(float(x))
            elif prev_f * fx < 0:
                roots.append(brentq(beam.frequency_function, prev_x, x, args=(mu,), xtol=1e-15,
                                    rtol=4 * np.finfo(float).eps, maxiter=200))
            if len(roots) == count:
                break
            prev_x, prev_f = x, fx
        lo, f_lo = float(grid[-1]), float(vals[-1])
    return np.array(roots[:count])


def test_the_scalar_frequency_function_has_numpys_bits():
    """On this machine the probe picks the scalar form, and it equals numpy's function on
    200 000 points of [0, 64] for several tip-mass ratios (arrays and single points)."""
    assert beam._scalar_frequency_function() is beam._frequency_scalar
    rng = np.random.default_rng(5)
    x = np.r_[rng.uniform(0.0, 64.0, 200_000), rng.uniform(0.0, 1e-4, 1000), 1e-6, 0.0]
    for mu in (0.0, 0.05, 0.37, 1.3, 9.0):
        ref = beam.frequency_function(x, mu)
        got = np.array([beam._frequency_scalar(v, mu) for v in x.tolist()])
        assert got.tobytes() == ref.tobytes()
        one = np.array([float(beam.frequency_function(v, mu)) for v in x[:300].tolist()])
        assert one.tobytes() == ref[:300].tobytes()


def test_a_scalar_form_with_other_bits_is_refused(monkeypatch):
    """The probe falls back to numpy's function when the scalar form differs anywhere on
    it (here by one ulp at one point in a hundred)."""
    true = beam._frequency_scalar

    def off(b, mu):
        v = true(b, mu)
        return math.nextafter(v, math.inf) if int(b * 1e6) % 100 == 0 else v

    beam._scalar_frequency_function.cache_clear()
    monkeypatch.setattr(beam, "_frequency_scalar", off)
    try:
        assert beam._scalar_frequency_function() is beam.frequency_function
    finally:
        beam._scalar_frequency_function.cache_clear()


def test_the_roots_are_those_of_the_walk():
    """The sign changes taken from the whole grid and Brent's method on the scalar form
    give the walk's roots bit for bit: 600 tip-mass ratios (the rig's 0.9-1.1 scale of
    the hiwin beam's among them, and none), 1 to 8 roots."""
    rng = np.random.default_rng(11)
    mus = np.r_[0.0, 1.0, rng.uniform(0.3, 0.45, 300), rng.uniform(0.0, 20.0, 298)]
    for mu in mus:
        count = int(rng.integers(1, 9))
        assert beam._frequency_roots(float(mu), count).tobytes() == \
            _roots_walk(float(mu), count).tobytes()


# ---------------------------------------------------------------- the baselines' references
def _profiles(rng):
    p0, p1 = rng.uniform(-0.4, 0.4, 2)
    t0, vmax, amax = rng.uniform(-0.2, 0.6), rng.uniform(0.05, 3.0), rng.uniform(0.5, 30.0)
    om, ze = rng.uniform(20.0, 300.0), rng.uniform(0.0, 0.05)
    out = []
    for q1 in (p1, p0):                               # a move, and none
        tr = profiles.trapezoid(p0, q1, t0, vmax, amax)
        out.append(tr)
        for imp in (profiles.zv_impulses, profiles.zvd_impulses):
            out.append(profiles.shaped(profiles.trapezoid(p0, q1, t0, vmax, amax),
                                       *imp(om, ze)))
    return out, t0


def test_profiles_on_times_in_order_equal_the_masks_and_the_samples():
    """``samples(t)`` on times in order (slices) equals the same times in another order (the
    masks), byte for byte, and the per-sample call; with samples exactly at the profile's
    corners (t0, the end of the acceleration, of the coast, of the move)."""
    rng = np.random.default_rng(3)
    for _ in range(60):
        profs, t0 = _profiles(rng)
        dt = float(rng.choice([1e-4, 2e-4, 1e-3]))
        t = rng.uniform(-0.5, 0.0) + dt * np.arange(int(rng.integers(2, 6000)))
        for f in profs:
            corners = [t0, t0 + getattr(f, "duration", 0.0)]
            tt = np.sort(np.r_[t, corners, np.nextafter(corners, np.inf)])
            perm = rng.permutation(len(tt))
            inorder = f.samples(tt)
            masked = f.samples(tt[perm])
            back = np.empty_like(masked)
            back[perm] = masked
            assert np.ascontiguousarray(inorder).tobytes() == back.tobytes()
            one = np.array([f(x) for x in tt[::37]], dtype=float)
            assert np.ascontiguousarray(inorder[::37]).tobytes() == one.tobytes()


def test_the_squares_are_pythons_pow():
    """On this machine numpy's ``power`` with an exponent array is libm's ``pow``: the
    trapezoid's squares equal ``x ** 2.0`` of Python floats on a million values (and not
    ``x * x`` everywhere), and a probe that finds a difference keeps the Python call."""
    from itertools import repeat

    assert profiles._power_is_libm()
    x = np.random.default_rng(4).uniform(-3.0, 3.0, 1_000_000)
    want = np.array([v ** 2.0 for v in x.tolist()])
    assert profiles._squares(x).tobytes() == want.tobytes()
    assert (x * x).tobytes() != want.tobytes()
    assert profiles._squares(x[:0]).shape == (0,)
    profiles._power_is_libm.cache_clear()
    real = np.power
    try:
        np.power = lambda a, b: real(a, b) * (1 + 2.0**-52)
        assert not profiles._power_is_libm()
        np.power = real
        assert profiles._squares(x[:1000]).tobytes() == want[:1000].tobytes()
        assert list(map(pow, x[:3].tolist(), repeat(2.0))) == want[:3].tolist()
    finally:
        np.power = real
        profiles._power_is_libm.cache_clear()


def test_the_trapezoid_parts_are_cut_where_the_masks_cut():
    """The acceleration, coast and deceleration slices of a move in order are the masks'
    parts at their exact boundaries (and with a coast that rounds to a negative length)."""
    for p0, p1, vmax, amax in ((0.0, 0.4, 2.0, 14.0), (0.3, -0.1, 0.5, 3.0),
                               (0.1, 0.1 + 2.0**-40, 2.0, 14.0), (0.0, 0.25 * 14.0 * 0.01, 2.0, 14.0)):
        f = profiles.trapezoid(p0, p1, 0.0, vmax, amax)
        T = f.duration
        tau = np.unique(np.r_[np.linspace(0.0, T, 997), np.nextafter(T / 2, 0.0), T / 2])
        tau = tau[(tau > 0) & (tau < T)]
        if len(tau) < 2:
            continue
        shuffled = np.random.default_rng(1).permutation(len(tau))
        a, b = f.samples(tau), f.samples(tau[shuffled])
        back = np.empty_like(b)
        back[shuffled] = b
        assert np.ascontiguousarray(a).tobytes() == back.tobytes()


# ---------------------------------------------------------------- the metrics
def _move_metrics_plain(t, log, start, stop, cfg):
    """The metrics of one move as session 16 computed them: one numpy expression each."""
    sl = slice(start, stop)
    tt = t[sl]
    e = log["tip_position"][sl] - log["target"][sl]
    outside = np.flatnonzero(np.abs(e) >= metrics.SETTLING_BAND)
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] + 1 < len(e):
        settling = float(tt[outside[-1] + 1] - tt[0])
    else:
        settling = None
    X = cfg.constraints.state
    violations = {}
    for k in CONSTRAINED_OUTPUTS:
        lo, hi = X.bounds(k)
        v = log[k][sl]
        violations[k] = int(np.sum((v < lo) | (v > hi)))
    u = log["u"][sl]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    tail = max(1, len(e) // 10)
    return {
        "start_time": float(tt[0]), "target": float(log["target"][start]),
        "settling_time": settling,
        **metrics.floor_settling(tt, e),
        "peak_tip_deflection": float(np.max(np.abs(log["tip_deflection"][sl]))),
        "peak_tip_deflection_rate": float(np.max(np.abs(log["tip_deflection_rate"][sl]))),
        "peak_base_velocity": float(np.max(np.abs(log["base_velocity"][sl]))),
        "violations": violations,
        "max_abs_input": float(np.max(np.abs(u))),
        "saturated_samples": int(np.sum(np.abs(u) > cfg.stage.input_limit)),
        "steady_state_error": float(np.mean(np.abs(e[-tail:]))),
        "iae": float(np.sum(np.abs(e)) * dt),
    }


def _log(rng, n, cfg):
    """A log like the fast loop's (columns of one row-major array) with values near and
    beyond the bounds, the input near its limit, the target with a few changes."""
    names = ("u", "u_applied", "tip_position", "tip_deflection", "tip_deflection_rate",
             "base_position", "base_velocity", "V", "status")
    rows = rng.normal(size=(n, len(names)))
    X = cfg.constraints.state
    for i, k in enumerate(names):
        if k in CONSTRAINED_OUTPUTS:
            lo, hi = X.bounds(k)
            rows[:, i] = rng.uniform(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo), n)
            rows[rng.integers(n, size=3), i] = [lo, hi, -0.0]
    rows[:, 0] *= cfg.stage.input_limit
    log = {k: rows[:, i] for i, k in enumerate(names)}
    target = np.full(n, 0.2)
    for c in rng.integers(1, n, size=int(rng.integers(0, 4))):
        target[c:] += rng.uniform(-0.1, 0.1)
    log["target"] = target
    log["tip_position"] = target + rng.normal(0.0, 1e-4, n) * np.exp(-np.arange(n) / (0.3 * n))
    return log


@pytest.mark.parametrize("seed", range(12))
def test_move_metrics_equal_one_expression_each(hiwin, seed):
    """The move's metrics with each pass made once equal the one-expression-per-metric form
    (repr of every value: bits, types, None), on logs with every constrained output near
    its bounds, NaN and infinities in some, and an asymmetric bound."""
    import dataclasses

    rng = np.random.default_rng(seed)
    cfg = hiwin
    if seed % 3 == 2:           # tip deflection bounds that are not symmetric
        X = cfg.constraints.state
        X = dataclasses.replace(X, tip_deflection=(-0.004, 0.005))
        cfg = dataclasses.replace(cfg, constraints=dataclasses.replace(cfg.constraints, state=X))
    n = int(rng.integers(2, 9000))
    t = 2e-4 * np.arange(n)
    log = _log(rng, n, cfg)
    if seed % 4 == 1:
        k = str(rng.choice(["tip_position", "tip_deflection", "base_velocity", "u"]))
        log[k] = log[k].copy()
        log[k][rng.integers(n)] = rng.choice([np.nan, np.inf, -np.inf])
    cuts = np.r_[0, np.flatnonzero(np.diff(log["target"]) != 0) + 1, n]
    for a, b in zip(cuts[:-1], cuts[1:]):
        assert repr(metrics.move_metrics(t, log, a, b, cfg)) == \
            repr(_move_metrics_plain(t, log, a, b, cfg))


def test_run_metrics_without_smoothness_is_the_rest(hiwin):
    """``run_metrics(..., smoothness=False)`` is ``run_metrics`` without the two smoothness
    entries, every other value the same."""
    from types import SimpleNamespace

    rng = np.random.default_rng(2)
    n = 5000
    r = SimpleNamespace(t=2e-4 * np.arange(n), log=_log(rng, n, hiwin), design=None)
    full = metrics.run_metrics(r, hiwin)
    lean = metrics.run_metrics(r, hiwin, smoothness=False)
    assert set(full) - set(lean) == {"total_variation_rate", "high_frequency_share"}
    assert repr({k: full[k] for k in lean}) == repr(lean)


# ---------------------------------------------------------------- the sensors' noise
def test_position_noise_is_the_generators_and_its_prefix():
    """The kept noise is ``default_rng(seed).normal(0, sigma, (rows, 2))`` for every length
    (a shorter run reads the first rows of a longer one's), read-only, and a new seed or
    sigma draws anew."""
    _NOISE.clear()
    for seed, sigma, rows in ((7, 3e-7, 7500), (7, 3e-7, 7500), (7, 3e-7, 1234), (7, 3e-7, 9001),
                              (7, 3e-7, 0), (8, 3e-7, 7500), (8, 1e-7, 7500), (2**32 - 1, 5e-7, 17)):
        got = position_noise(seed, sigma, rows)
        want = np.random.default_rng(seed).normal(0.0, sigma, (rows, 2))
        assert got.shape == (rows, 2) and got.tobytes() == want.tobytes()
        assert not got.flags.writeable
    with pytest.raises(ValueError, match="rows = -1: must be >= 0"):
        position_noise(1, 1e-7, -1)


# ---------------------------------------------------------------- the disturbance's samples
def test_disturbance_samples_kept_are_the_computed_ones():
    """``samples`` keeps its last array: every kind gives its computed values on the same
    times again, on other times (a -0.0 for a +0.0 among them, another length, a scalar)
    its own, read-only, and another disturbance of equal fields the same."""
    from flexbeam.simulation.disturbance import Disturbance

    t = 2e-4 * np.arange(7500)
    other = t.copy()
    other[0] = -0.0
    kinds = [Disturbance("none"), Disturbance("adversarial", 0.4), Disturbance("constant", 0.3),
             Disturbance("step", 0.2, 0.5), Disturbance("sine", 0.3, 17.0),
             Disturbance("square", 0.3, 17.0), Disturbance("random", 0.3, seed=9),
             Disturbance("file", 0.5, 0.01, values=(0.1, -0.5, 0.2))]
    for d in kinds:
        for times in (t, t, other, t[:100], t[::3], np.float64(0.123)):
            want = d._samples(np.asarray(times, dtype=float))
            got = d.samples(times)
            assert got.shape == np.shape(want) and got.tobytes() == want.tobytes()
            assert not got.flags.writeable
        twin = Disturbance(d.kind, d.amplitude, d.parameter, d.seed, d.path, d.values)
        assert twin.samples(t).tobytes() == d._samples(t).tobytes()
    sine = Disturbance("sine", 0.3, 17.0)
    assert np.signbit(sine.samples(other)[0]) and not np.signbit(sine.samples(t)[0])


def test_the_truth_simulator_builds_its_plant_when_first_used(hiwin):
    """Before its first step the simulator's state is the start state the C plant would
    hold (the same bits), no plant is built by reading it, and stepping builds it with the
    start state as given then (a later change of the caller's array does not count)."""
    from flexbeam.simulation.truth import TruthSimulator

    x0 = np.random.default_rng(1).normal(0.0, 1e-3, 8)
    tr = TruthSimulator(hiwin, 2e-4, x0=x0)
    assert tr.x.tobytes() == x0.tobytes() and "plant" not in tr.__dict__
    ref = TruthSimulator(hiwin, 2e-4, x0=x0.copy())
    assert ref.plant.x.tobytes() == x0.tobytes()
    x0[:] = 0.0
    tr.step(0.3)
    ref.step(0.3)
    assert tr.x.tobytes() == ref.x.tobytes() and np.any(tr.x != 0)
    assert tr.strain_row.tobytes() == ref.strain_row.tobytes()
