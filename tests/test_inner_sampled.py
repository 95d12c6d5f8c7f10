"""The sampled-data check of the inner loop: search vs closed-loop run vs the C law."""

from dataclasses import replace

import numpy as np
import pytest

from flexbeam import runtime
from flexbeam.inner.design import design_inner
from flexbeam.inner.law import law_parameters
from flexbeam.inner.sampled import sampled_invariant_level
from flexbeam.model.plant import zoh
from flexbeam.simulation import parse_disturbance, parse_target, simulate_c1


def _at(cfg, fs):
    return replace(cfg, inner=replace(cfg.inner, sample_rate=fs))


def test_the_excursion_shrinks_to_the_continuous_certificate_as_the_rate_grows(hiwin):
    ratios = []
    for fs in (5_000.0, 10_000.0, 25_000.0, 100_000.0):
        d = design_inner(_at(hiwin, fs))
        assert np.isfinite(d.sampled.ratio) and d.sampled.sample_period == 1 / fs
        ratios.append(d.sampled.ratio)
    assert ratios == sorted(ratios, reverse=True)
    assert ratios[0] > 1.1                       # 5 kHz: 1.22 (docs/paper-notes.md N20)
    assert ratios[-1] < 1.002                    # 100 kHz: Lemma 1 up to one tiny step


def test_the_search_is_seeded_and_the_design_carries_it(hiwin):
    d = design_inner(hiwin)
    p = law_parameters(d)
    a = sampled_invariant_level(p, d.model.A, d.model.B, d.disturbance_bound, starts=300)
    b = sampled_invariant_level(p, d.model.A, d.model.B, d.disturbance_bound, starts=300)
    assert a.ratio == b.ratio and np.array_equal(a.worst_z0, b.worst_z0)
    assert d.sampled.ratio >= a.ratio            # the bigger search finds at least as much
    chk = d.certificate.check("sampled_state_margins")
    assert chk.value == pytest.approx(max(1.0, d.sampled.ratio)) and chk.ok
    assert any("leaves Omega" in n for n in d.certificate.notes)
    with pytest.raises(ValueError, match="sample_period"):
        sampled_invariant_level(p, d.model.A, d.model.B, 1.0, sample_period=0.0)


def test_the_worst_trajectory_replayed_with_the_c_law_reaches_the_same_level(hiwin):
    """Independent replay: the C inner law (runtime) and a fine ZOH of the model, from the
    worst start the search found."""
    d = design_inner(hiwin)
    s = d.sampled
    law = runtime.InnerLaw(law_parameters(d), delta_hat=s.worst_delta_hat0)
    T = s.sample_period
    A, B = d.model.A, d.model.B
    fine = [zoh(A, B, T * j / 40) for j in range(1, 41)]
    z = s.worst_z0.copy()
    peak = z @ d.P @ z
    zero = np.zeros_like(z)
    for _ in range(int(np.ceil(s.worst_time / T)) + 2):
        u, _ = law.step(z, zero, 0.0)
        zpb = z @ d.PB
        drive = u + d.disturbance_bound * np.sign(zpb)
        for Ph, Ga in fine:
            zz = Ph @ z + Ga[:, 0] * drive
            peak = max(peak, zz @ d.P @ zz)
        z = zz
    assert peak / d.c2 == pytest.approx(s.ratio, rel=2e-3)   # 4 vs 40 points per sample


def test_c1_at_5khz_stays_within_the_sampled_level_with_adversarial_disturbance(hiwin):
    """The paper's rate: the closed loop leaves Omega (N20) but stays below rho c2, inside X,
    unsaturated: what the sampled certificate claims. The search is the harder adversary
    (any start in the band), so the run must not exceed it."""
    cfg = replace(hiwin, simulation=replace(hiwin.simulation, sensor_resolution=0.0,
                                            coulomb_friction=0.0, truth_modes=1))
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


def test_a_slow_inner_loop_is_not_certified_and_says_why(hiwin):
    d = design_inner(_at(hiwin, 2_000.0))       # V grows by two orders of magnitude
    assert not d.certified
    failed = {c.name for c in d.certificate.failed}
    assert "sampled_state_margins" in failed and "reference_input_budget" in failed
    assert d.certificate.check("margin_tip_deflection_rate").ok  # the continuous ones hold
