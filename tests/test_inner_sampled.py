"""The sampled-data check of the inner loop: search vs closed-loop run vs the C law."""

from dataclasses import replace

import numpy as np
import pytest

from flexbeam import runtime
from flexbeam.inner.design import design_inner
from flexbeam.inner.law import law_parameters
from flexbeam.inner.sampled import resonant_disturbance, sampled_invariant_level
from flexbeam.model.plant import zoh
from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1

@pytest.fixture(scope="module")
def hiwin(hiwin):
    """These tests are of the paper's switching term sigma_1 of (18); configs/hiwin-switching.toml runs
    the one-step form (docs/paper-notes.md N27)."""
    from dataclasses import replace as _replace

    return _replace(hiwin, inner=_replace(hiwin.inner, switching="paper"))



def _at(cfg, fs):
    return replace(cfg, inner=replace(cfg.inner, sample_rate=fs))


def test_the_excursion_shrinks_to_the_continuous_certificate_as_the_rate_grows(hiwin):
    ratios = []
    for fs in (5_000.0, 10_000.0, 25_000.0, 100_000.0):
        d = design_inner(_at(hiwin, fs))
        assert np.isfinite(d.sampled.ratio) and d.sampled.sample_period == 1 / fs
        ratios.append(d.sampled.ratio)
    assert ratios == sorted(ratios, reverse=True)
    assert ratios[0] > 3                         # 5 kHz: ~4.9, a resonant square wave (N20)
    assert ratios[-1] < 1.002                    # 100 kHz: Lemma 1 up to one tiny step


def test_relaxing_to_kz_outside_omega_is_far_worse_when_sampled(hiwin):
    """The evidence for relax_factor = 0 (N13): with the blend back to Kz at 4 c2, the
    resonant square wave at 5 kHz escapes to the weak linear loop (V ~570 c2)."""
    paper = design_inner(hiwin)
    blend = design_inner(replace(hiwin, inner=replace(hiwin.inner, relax_factor=4.0)))
    assert paper.c_relax == 0.0
    assert blend.sampled.ratio > 100 > 20 * paper.sampled.ratio


def test_the_search_is_seeded_and_the_design_carries_it(hiwin):
    d = design_inner(hiwin)
    p = law_parameters(d)
    a = sampled_invariant_level(p, d.model.A, d.model.B, d.disturbance_bound, starts=300)
    b = sampled_invariant_level(p, d.model.A, d.model.B, d.disturbance_bound, starts=300)
    assert a.ratio == b.ratio and np.array_equal(a.worst_z0, b.worst_z0)
    assert d.sampled.ratio >= a.ratio            # the bigger search finds at least as much
    chk = d.sampled_certificate.check("sampled_state_margins")
    assert chk.value == pytest.approx(max(1.0, d.sampled.ratio)) and not chk.ok
    assert d.certified and not d.sampled_certified          # Lemma 1 holds, 5 kHz does not
    assert any("not certified" in n for n in d.certificate.notes)
    fast = design_inner(_at(hiwin, 25_000.0))
    assert fast.sampled_certified and fast.sampled.ratio < fast.c2_limit_state / fast.c2
    with pytest.raises(ValueError, match="sample_period"):
        sampled_invariant_level(p, d.model.A, d.model.B, 1.0, sample_period=0.0)


def _replay(d, s, steps, points):
    """The C inner law (runtime) and a fine ZOH of the model, from the search's worst start
    with its worst disturbance."""
    law = runtime.InnerLaw(law_parameters(d), delta_hat=s.worst_delta_hat0)
    T = s.sample_period
    A, B = d.model.A, d.model.B
    fine = [zoh(A, B, T * j / points) for j in range(1, points + 1)]
    z = s.worst_z0.copy()
    peak = z @ d.P @ z
    zero = np.zeros_like(z)
    for k in range(steps):
        u, _ = law.step(z, zero, 0.0)
        if s.worst_kind == "adversarial":
            dist = d.disturbance_bound * np.sign(z @ d.PB)
        else:
            dist = float(resonant_disturbance(s.worst_kind, d.disturbance_bound,
                                              s.worst_frequency, s.worst_phase, k * T))
        for Ph, Ga in fine:
            zz = Ph @ z + Ga[:, 0] * (u + dist)
            peak = max(peak, zz @ d.P @ zz)
        z = zz
    return peak / d.c2


def test_the_worst_trajectories_replayed_with_the_c_law_reach_the_same_level(hiwin):
    d = design_inner(hiwin)                       # 5 kHz: a resonant disturbance
    s = d.sampled
    assert s.worst_kind in ("sine", "square") and 11 < s.worst_frequency < 12.5
    steps = int(np.ceil(s.worst_time / s.sample_period)) + 1
    # thousands of samples of a chattering sigma_1: C and numpy rounding drift apart a little
    assert _replay(d, s, steps, 1) == pytest.approx(s.ratio, rel=2e-2)
    fast = design_inner(_at(hiwin, 50_000.0))     # 50 kHz: the greedy adversary near the shell
    f = fast.sampled
    assert f.worst_kind == "adversarial"
    steps = int(np.ceil(f.worst_time / f.sample_period)) + 2
    assert _replay(fast, f, steps, 40) == pytest.approx(f.ratio, rel=2e-3)  # 4 vs 40 points


def test_c1_at_5khz_stays_within_the_sampled_level_with_adversarial_disturbance(hiwin):
    """The paper's rate: with the greedy adversary the closed loop leaves Omega (N20) but stays
    below rho c2, inside X, unsaturated; the search (any start in the band, and the resonant
    family) is the harder adversary, so the run must not exceed it."""
    # the search is of the paper's law on the exact state: run that law (N20, N26)
    cfg = replace(hiwin, simulation=replace(hiwin.simulation, sensor_resolution=0.0,
                                            coulomb_friction=0.0, truth_modes=1),
                  inner=replace(hiwin.inner, estimator="differencing"))
    r = simulate_c1(cfg, duration=2.0, target=parse_target("square:0,0.4@1"),
                    disturbance=parse_disturbance("adversarial", hiwin.disturbance_bound),
                    exact_velocity=True)
    d = r.design
    assert d.certified
    v = r.log["V"] / d.c2
    assert np.all(np.isfinite(v))
    assert 1.0 < v.max() <= d.sampled.ratio
    assert np.all(np.abs(r.log["u"]) <= hiwin.stage.input_limit)
    X = hiwin.constraints.state
    for k in ("tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"):
        lo, hi = X.bounds(k)
        assert np.all((r.log[k] >= lo) & (r.log[k] <= hi)), k


def test_a_slow_inner_loop_is_not_sampled_certified_and_says_why(hiwin):
    d = design_inner(_at(hiwin, 2_000.0))       # V grows by two orders of magnitude
    assert d.certified and not d.sampled_certified
    failed = {c.name for c in d.sampled_certificate.failed}
    assert failed == {"sampled_state_margins", "sampled_no_saturation"}

