"""The inner-loop design report: certificate, spillover, and a proposal when a check fails."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..model.plant import state_space
from .certificate import Check
from .design import InnerDesign, design_inner, proposal
from .spillover import SpilloverResult, spillover

__all__ = ["DesignReport", "design_report"]


@dataclass(frozen=True)
class DesignReport:
    """A design, its spillover check on the truth plant, (if it fails) a proposal, and the
    certificate of the moves on the declared truth (:mod:`~flexbeam.inner.moves`; with the
    Kalman filter). The verdict is Lemma 1's for the switching law and the move
    certificate's for a linear law (``switching = "none"``), which Lemma 1 does not cover."""

    design: InnerDesign
    spillover: SpilloverResult
    truth_modes: int
    proposal: InnerDesign | None
    moves: object = None

    @property
    def checks(self) -> tuple[Check, ...]:
        sp = self.spillover
        extra = (
            Check("spillover_continuous", sp.least_stable_continuous.real, 0.0, "<",
                  f"Remark 3: linear region on the {self.truth_modes}-mode plant, q1 = w/phi1(L): "
                  "largest real part < 0"),
            Check("spillover_discrete", abs(sp.least_stable_discrete), 1.0, "<",
                  "the same loop sampled at the inner rate: largest |z| < 1"),
        )
        return self.design.certificate.checks + extra

    @property
    def lemma_1_certified(self) -> bool:
        """Every condition of Lemma 1 (continuous time, one mode) and of the spillover."""
        return all(c.ok for c in self.checks)

    @property
    def linear_law(self) -> bool:
        return self.design.switching == "none"

    @property
    def certified(self) -> bool:
        if self.linear_law:
            return self.moves is not None and self.moves.certified
        return self.lemma_1_certified

    def text(self, source: str) -> str:
        d, sp = self.design, self.spillover
        scope = ("the moves on the declared truth, sampled" if self.linear_law
                 else "Lemma 1: continuous time, one mode")
        if self.linear_law and self.moves is not None:
            f = self.moves.family
            scope += ("; every move length" if f.exact else
                      f"; at the grid's {f.distances.size} move lengths, not proven between "
                      f"them: --exact-moves for every length (N44)")
        out = [f"flexbeam design: {source}  ->  {'CERTIFIED' if self.certified else 'NOT CERTIFIED'}"
               f" ({scope})",
               f"  K = {np.array2string(d.K, precision=6)}",
               "  closed-loop poles (A - BK): " + ", ".join(
                   f"{p.real:.5g}{p.imag:+.5g}j" for p in d.closed_loop_poles),
               f"  PB = {np.array2string(d.PB, precision=6)}",
               f"  epsilon = {d.epsilon:.6g}, c1 = {d.c1:.6g}, c2 = {d.c2:.6g}; "
               f"c2 limits: input {d.c2_limit_input:.6g}, state {d.c2_limit_state:.6g}",
               f"  D in (18) = {d.sigma_disturbance:.6g} V (d = {d.disturbance_bound:.6g}"
               + (f", integrator bound {d.integrator_bound:.6g})" if d.integrator else ", no integrator)"),
               f"  certified reference budget |u_r| <= {d.reference_input_limit:.6g} V",
               f"  Lemma 2 steady-state bound |e_r| <= {d.steady_state_bound:.6g} m",
               f"  spillover ({self.truth_modes} modes): least stable {sp.least_stable_continuous:.5g}"
               f" (continuous), |z| = {abs(sp.least_stable_discrete):.8f} (discrete)",
               ""]
        if self.linear_law:
            out.append("  Lemma 1 does not cover this linear law (switching = none): its "
                       "conditions are listed for reference; the verdict is the move "
                       "certificate's (below)")
        out.append(f"  {'check':<30} {'value':>14} {'':2} {'limit':>14}  result")
        for c in self.checks:
            out.append(f"  {c.name:<30} {c.value:14.6g} {c.relation:2} {c.limit:14.6g}  "
                       f"{'ok' if c.ok else 'FAIL'}")
        sc = d.sampled_certificate
        out.append(f"  sampled at {d.sample_rate:g} Hz (not part of Lemma 1): V reaches "
                   f"{d.sampled.ratio:.4g} c2 ({d.sampled.worst_disturbance}) -> "
                   f"{'certified' if sc.certified else 'NOT CERTIFIED'}")
        for c in sc.checks:
            out.append(f"  {c.name:<30} {c.value:14.6g} {c.relation:2} {c.limit:14.6g}  "
                       f"{'ok' if c.ok else 'FAIL'}")
        for n in d.certificate.notes:
            out.append(f"  note: {n}")
        if not self.lemma_1_certified and not self.linear_law:
            out.append("")
            for c in self.checks:
                if not c.ok:
                    out.append(f"  FAILED {c.name}: {c.description} "
                               f"({c.value:.6g} {c.relation} {c.limit:.6g} does not hold)")
            if self.proposal is not None:
                p = self.proposal
                status = "certifies" if p.certified else "still fails: " + ", ".join(
                    c.name for c in p.certificate.failed)
                out.append(f"  proposal (same K, Q): epsilon = {p.epsilon:.6g}, c1 = {p.c1:.6g}, "
                           f"c2 = {p.c2:.6g}, budget {p.reference_input_limit:.6g} V -> {status}")
            if not self.spillover.stable:
                out.append("  spillover: add structural damping to [beam] damping_ratios, lower "
                           "the modal gains of K, or filter the deflection measurement")
        return "\n".join(out)


def design_report(cfg: Config, moves: bool = True) -> DesignReport:
    """Design, certify, check spillover on ``[inner] spillover_modes`` modes, propose a fix,
    and (``moves``, with the Kalman filter) the certificate of the moves."""
    d = design_inner(cfg)
    modes = max(cfg.inner.spillover_modes, cfg.modes)
    sp = spillover(d, state_space(cfg, modes))
    prop = None if d.certified or d.switching == "none" else proposal(cfg, d)
    mc = None
    if moves and d.estimator is not None:
        from .moves import move_certificate

        mc = move_certificate(cfg, d)
    return DesignReport(design=d, spillover=sp, truth_modes=modes, proposal=prop, moves=mc)
