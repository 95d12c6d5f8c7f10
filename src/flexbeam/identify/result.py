"""The identification of a log: estimates with intervals, and the function that computes them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from .frf import log_responses
from .log import RigLog
from .modal import ModalFit, fit_modes
from .stage import CONFIDENCE, StageFit, fit_stage, simultaneous_level

__all__ = ["Estimate", "Identification", "identify"]


@dataclass(frozen=True)
class Estimate:
    """A value and its interval ``[low, high]`` (SI units), one of a family that holds
    together at ``CONFIDENCE`` (:attr:`Identification.interval_level` each)."""

    value: float
    low: float
    high: float

    def as_json(self) -> list:
        return [self.value, [self.low, self.high]]

    @property
    def relative_half_width(self) -> float:
        return max(self.high - self.value, self.value - self.low) / abs(self.value)

    def contains(self, x: float) -> bool:
        return self.low <= x <= self.high


@dataclass(frozen=True)
class Identification:
    r"""What :func:`identify` found in a log.

    Attributes
    ----------
    omega, zeta, participation : tuple of Estimate
        Per mode: :math:`\omega_i` (rad/s), :math:`\zeta_i`, :math:`r_i=\varphi_i(L)M_{qi}`.
    k_over_mass, b_over_mass, coulomb_over_mass : Estimate
        :math:`k/M_b` (m/(V s^2)), :math:`b/M_b` (1/s), :math:`F_c/M_b` (m/s^2).
    stage : StageFit
    modal : ModalFit
    responses : dict of FrequencyResponse
        ``base_to_tip``, ``input_to_base``, ``input_to_tip``.
    confidence : float
        Level at which each family holds together: the N frequencies, the N damping ratios,
        the N participations, the stage's ratios
        (:func:`~flexbeam.identify.stage.simultaneous_level`).
    source : str
    """

    omega: tuple[Estimate, ...]
    zeta: tuple[Estimate, ...]
    participation: tuple[Estimate, ...]
    k_over_mass: Estimate
    b_over_mass: Estimate
    coulomb_over_mass: Estimate
    stage: StageFit
    modal: ModalFit
    responses: dict
    confidence: float = CONFIDENCE
    source: str = ""

    @property
    def interval_level(self) -> dict:
        """Level of each single interval: ``{"modal": ..., "stage": ...}`` (Šidák over the
        N modes and over the stage's ratios)."""
        return {"modal": simultaneous_level(len(self.omega), self.confidence),
                "stage": simultaneous_level(len(self.stage.theta), self.confidence)}

    @property
    def interval_text(self) -> str:
        """The intervals' levels in words (for the CLI, the report and the written config)."""
        lv = self.interval_level
        return (f"intervals hold together at {self.confidence:.0%} per family (omega, zeta, "
                f"participation over the modes: {lv['modal']:.1%} each; stage ratios: "
                f"{lv['stage']:.1%} each)")

    def as_json(self) -> dict:
        """Keys ``omega``, ``zeta``, ``participation`` (lists of ``[value, [low, high]]``),
        ``k_over_mass``, ``b_over_mass``, ``coulomb_over_mass`` (``[value, [low, high]]``),
        ``confidence`` (each family's joint level), ``interval_level`` (each interval's)."""
        return {"omega": [e.as_json() for e in self.omega],
                "zeta": [e.as_json() for e in self.zeta],
                "participation": [e.as_json() for e in self.participation],
                "k_over_mass": self.k_over_mass.as_json(),
                "b_over_mass": self.b_over_mass.as_json(),
                "coulomb_over_mass": self.coulomb_over_mass.as_json(),
                "confidence": self.confidence, "interval_level": self.interval_level,
                "chi2_reduced": self.modal.chi2_reduced,
                "lines": self.modal.lines, "periods": self.responses["base_to_tip"].periods}


def _est(v, iv) -> Estimate:
    return Estimate(float(v), float(iv[0]), float(iv[1]))


def identify(log: RigLog, modes: int = 3, prior: Config | None = None) -> Identification:
    r"""Identify the stage and the first ``modes`` beam modes from ``log``.

    The beam first: the three responses of
    :func:`~flexbeam.identify.frf.log_responses`, and the modal fit of the base-to-tip one
    (:func:`~flexbeam.identify.modal.fit_modes`, started near the ``prior`` config's
    frequencies when given). Then the stage (:func:`~flexbeam.identify.stage.fit_stage`)
    with its low-pass below the identified first mode.

    Raises
    ------
    ValueError
        When the response shows fewer than ``modes`` resonances.
    """
    if not isinstance(modes, int) or modes < 1:
        raise ValueError(f"--modes = {modes!r}: must be an integer >= 1")
    responses = log_responses(log)
    guess = None
    if prior is not None:
        from .excitation import model_modes

        om = model_modes(prior).omega
        if len(om) < modes:
            from ..model.beam import beam_modes

            om = beam_modes(prior.beam, prior.stage, modes).omega
        guess = om[:modes]
    modal = fit_modes(responses["base_to_tip"], modes, guess)
    stage = fit_stage(log, float(modal.omega[0]) / (2 * np.pi))
    m = modal
    return Identification(
        omega=tuple(_est(v, iv) for v, iv in zip(m.omega, m.omega_interval)),
        zeta=tuple(_est(v, iv) for v, iv in zip(m.zeta, m.zeta_interval)),
        participation=tuple(_est(v, iv) for v, iv in zip(m.participation,
                                                           m.participation_interval)),
        k_over_mass=_est(stage.theta[0], stage.interval[0]),
        b_over_mass=_est(stage.theta[1], stage.interval[1]),
        coulomb_over_mass=_est(stage.theta[2], stage.interval[2]),
        stage=stage, modal=modal, responses=responses, source=log.source)
