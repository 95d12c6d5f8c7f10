"""The targets' ``samples`` (one array) against their per-sample calls, bit for bit."""

import numpy as np
import pytest

from flexbeam.baselines.fastest import chain_target
from flexbeam.simulation.run import target_samples
from flexbeam.simulation.targets import parse_target

DT = 1.0 / 5000.0
T = DT * np.arange(200_000)         # 40 s at 5 kHz, as simulate_baseline builds its times


def _per_sample(target, t):
    return np.array([target(tk) for tk in t], dtype=float)


def _same_bits(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("spec", ["square:0,0.4@15", "square:-0.3,0.25@0.0137",
                                  "square:0.1,-0.0@1e-3", "step:0.4", "-0.0", "0.25"])
def test_square_and_step_samples_are_the_per_sample_values(spec):
    target = parse_target(spec)
    assert _same_bits(target_samples(target, T), _per_sample(target, T))


def test_the_chained_target_samples_are_the_per_sample_values():
    rng = np.random.default_rng(7)
    for _ in range(20):
        m = int(rng.integers(1, 9))
        goals = rng.uniform(-0.5, 0.5, m).tolist()
        ends = np.cumsum(rng.uniform(0.1, 6.0, m))
        # times exactly at the ends (the right side of each step), around them and past the last
        t = np.sort(np.r_[T[::7], ends, np.nextafter(ends, 0), np.nextafter(ends, 99),
                          ends[-1] + 5.0])
        target = chain_target(goals, ends)
        v = target_samples(target, t)
        assert _same_bits(v, _per_sample(target, t))
        # and the definition, written out per sample
        ref = np.array([goals[min(int(np.searchsorted(ends, tk, side="right")), m - 1)]
                        for tk in t])
        assert _same_bits(v, ref)
    assert chain_target([0.4, -0.0], [1.0, 2.0]).positions == (0.4, -0.0)


def test_a_target_without_samples_is_called_per_sample():
    calls = []

    def target(t):
        calls.append(t)
        return 0.5 if t > 1.0 else 0.0
    v = target_samples(target, T[:10_000])
    assert len(calls) == 10_000 and _same_bits(v, _per_sample(target, T[:10_000]))


def test_a_wrong_samples_method_is_caught():
    """The comparison can fail: a chained target whose ``samples`` rounds the times first."""
    goals, ends = [0.1, 0.2, 0.3], np.array([1.0000001, 2.0, 3.0])
    good = chain_target(goals, ends)
    bad = chain_target(goals, ends)
    bad.samples = lambda t: np.asarray(good.samples(np.round(np.asarray(t), 3)))
    t = np.linspace(0.0, 4.0, 400_001)
    assert not _same_bits(target_samples(bad, t), _per_sample(bad, t))
