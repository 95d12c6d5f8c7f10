"""Falsification search of the inner loop as it runs: sampled, on the multi-mode truth, with frequency errors."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..config import CONSTRAINED_OUTPUTS, Config

__all__ = ["TruthTrial", "TruthSearch", "falsify_on_truth", "DEFAULT_SQUARE_FREQUENCIES"]

#: Square-wave frequencies (Hz) tried: around the loop's lightly damped pair (11.74 Hz), below
#: and above it, and mode 2 of the beam.
DEFAULT_SQUARE_FREQUENCIES = (4.0, 8.0, 11.0, 11.74, 12.5, 16.0, 25.0, 78.0)


@dataclass(frozen=True)
class TruthTrial:
    """One run of the search: the truth's frequency scale per mode, the disturbance, and what
    the loop did (peak :math:`V/c_2`, samples outside X, peak :math:`|\\dot w|`)."""

    scale: tuple[float, ...]
    disturbance: str
    peak_V_over_c2: float
    samples_outside_x: int
    peak_tip_deflection_rate: float
    high_frequency_share: float
    samples_saturated: int = 0


@dataclass(frozen=True)
class TruthSearch:
    """All trials and the worst by :math:`V/c_2` and by samples outside X."""

    trials: tuple[TruthTrial, ...]
    duration: float
    linear: bool = False

    @property
    def worst_V(self) -> TruthTrial:
        return max(self.trials, key=lambda t: t.peak_V_over_c2)

    @property
    def worst_outside(self) -> TruthTrial:
        return max(self.trials, key=lambda t: (t.samples_outside_x, t.peak_V_over_c2))

    @property
    def passed(self) -> bool:
        """No trial leaves Omega or X; for a linear law (``switching = "none"``), whose
        certificate is the one of the moves (X and :math:`|u| \le u_M`, not Omega, N31), no
        trial leaves X or saturates the input."""
        if self.linear:
            return all(t.samples_outside_x == 0 and t.samples_saturated == 0
                       for t in self.trials)
        return all(t.peak_V_over_c2 <= 1.0 and t.samples_outside_x == 0 for t in self.trials)


def _scaled(cfg: Config, scale) -> Config:
    from ..model.plant import state_space

    modes = max(cfg.simulation.truth_modes, cfg.modes)
    omega = state_space(cfg, modes).modes.omega * np.asarray(scale, float)
    return replace(cfg, beam=replace(cfg.beam, measured_frequencies=tuple(map(float, omega))))


def falsify_on_truth(cfg: Config, design=None, planner=None, *, uncertainty=None,
                     duration: float = 1.0, target: float = 0.4,
                     frequencies=DEFAULT_SQUARE_FREQUENCIES) -> TruthSearch:
    r"""Attack the loop as it runs: the demo move (rest at 0 to ``target``) on the truth of
    ``cfg`` (``[simulation] truth_modes`` modes, its friction and sensors) at the inner rate,
    with the mode frequencies at their nominal values and scaled by :math:`1 \pm \delta`
    (mode 1 alone, modes 2 and up together), under: no disturbance, a constant
    ``d``, the greedy adversary :math:`d\,\mathrm{sign}(z^TPB)`, and square waves of size ``d``
    at ``frequencies``.

    ``uncertainty`` is :math:`\delta`: one number, or one per truth mode; by default the
    declared ``[beam] frequency_uncertainty`` of ``cfg``.

    This is a search, not a proof: a trial that leaves Omega or X is a counterexample, which
    ``flexbeam simulate --disturbance SPEC`` replays on the nominal truth.
    """
    from ..analysis.metrics import input_smoothness
    from ..inner.design import design_inner
    from ..outer.setup import planner_for
    from ..simulation.closed_loop import simulate_c1
    from ..simulation.disturbance import Disturbance

    design = design or design_inner(cfg)
    if planner is None:
        planner, _ = planner_for(cfg, design=design)
    d = cfg.disturbance_bound
    modes = max(cfg.simulation.truth_modes, cfg.modes)
    if uncertainty is None:
        delta = np.array([cfg.beam.frequency_uncertainty_of(i) for i in range(modes)])
    else:
        delta = np.broadcast_to(np.asarray(uncertainty, float), (modes,)).copy()
    if not (np.all(np.isfinite(delta)) and np.all((delta >= 0) & (delta < 0.5))):
        raise ValueError(f"uncertainty = {uncertainty!r}: every entry must be in [0, 0.5)")
    scales = [np.ones(modes)]
    for sign in (-1.0, 1.0):
        if delta[0] > 0:
            one = np.ones(modes)
            one[0] = 1 + sign * delta[0]
            scales.append(one)
        if modes > 1 and np.any(delta[1:] > 0):
            rest = np.ones(modes)
            rest[1:] = 1 + sign * delta[1:]
            scales.append(rest)
    dists = [Disturbance("none", 0.0), Disturbance("constant", d), Disturbance("adversarial", d)]
    dists += [Disturbance("square", d, float(f)) for f in frequencies]
    X = cfg.constraints.state
    trials = []
    for scale in scales:
        c = _scaled(cfg, scale)
        for dist in dists:
            r = simulate_c1(c, duration=duration, target=lambda t: target, disturbance=dist,
                            design=design, planner=planner)
            out = 0
            for k in CONSTRAINED_OUTPUTS:
                lo, hi = X.bounds(k)
                v = r.log[k]
                out += int(np.sum((v < lo) | (v > hi)))
            sm = input_smoothness(r.t, r.log["u_applied"])
            trials.append(TruthTrial(
                scale=tuple(float(v) for v in scale), disturbance=dist.spec,
                peak_V_over_c2=float(np.max(r.log["V"]) / design.c2), samples_outside_x=out,
                peak_tip_deflection_rate=float(np.max(np.abs(r.log["tip_deflection_rate"]))),
                high_frequency_share=sm["high_frequency_share"],
                samples_saturated=int(np.sum(np.abs(r.log["u"]) > cfg.stage.input_limit))))
    return TruthSearch(trials=tuple(trials), duration=duration,
                       linear=design.switching == "none")
