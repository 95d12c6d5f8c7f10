"""The truth plant of a config and its sensors, step by step: a thin wrapper of the C plant (runtime.Plant)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..config import Config
from ..model.plant import StateSpaceModel, state_space, zoh

__all__ = ["Measurement", "TruthSimulator", "truth_model", "strain_row", "position_noise"]


def truth_model(cfg: Config) -> StateSpaceModel:
    """The simulator's plant: ``[simulation] truth_modes`` modes (at least the model's)."""
    return state_space(cfg, max(cfg.simulation.truth_modes, cfg.modes))


def position_noise(seed: int, sigma: float, rows: int) -> np.ndarray:
    r"""The position sensors' noise of a run, ``(rows, 2)`` (m; tip and base per sample):
    ``numpy.random.default_rng(seed).normal(0.0, sigma, (rows, 2))``, read-only.

    The draws fill the array row by row, so the first rows of a longer array are those of a
    shorter one; the last array is kept (by seed and sigma) and serves every run of the
    same seed up to its length: a campaign case runs each controller with the case's seed
    (C1, C3 and ZVD the same 15 000 draws, 0.2 ms each).
    """
    rows = int(rows)
    if rows < 0:
        raise ValueError(f"rows = {rows!r}: must be >= 0")
    key = (int(seed), float(sigma))
    kept = _NOISE.get(key)
    if kept is None or len(kept) < rows:
        kept = np.random.default_rng(seed).normal(0.0, sigma, (rows, 2))
        kept.flags.writeable = False
        _NOISE.clear()
        _NOISE[key] = kept
    return kept[:rows]


#: :func:`position_noise`'s last array, by ``(seed, sigma)``.
_NOISE: dict = {}


def strain_row(cfg: Config, model: StateSpaceModel) -> np.ndarray:
    r"""The bending strain at the base of the beam as a row of the state,
    :math:`\varepsilon = \tfrac{t}{2} w''(0, t) = \tfrac{t}{2}\sum_i \phi_i''(0)\,\eta_i`."""
    bm = model.modes
    row = np.zeros(model.n_states)
    row[0:2 * bm.count:2] = [0.5 * cfg.beam.thickness * bm.curvature(i, 0.0)
                             for i in range(bm.count)]
    return row


@dataclass
class Measurement:
    """What the sensors give at one sample (all in SI units)."""

    tip_deflection: float
    tip_deflection_rate: float
    base_position: float
    base_velocity: float
    base_strain: float

    def controller_state(self, phi1_tip: float) -> np.ndarray:
        """``[w/phi1(L), w'/phi1(L), p_b, p_b']``: the one-mode state as in section VIII.B."""
        return np.array([self.tip_deflection / phi1_tip, self.tip_deflection_rate / phi1_tip,
                         self.base_position, self.base_velocity])


class TruthSimulator:
    r"""Truth plant at the inner rate with the sensors of section VIII.A: the C plant
    (:class:`flexbeam.runtime.Plant`, ``runtime/src/sim.c``) driven one sample at a time.

    Tip and base positions quantised to the sensor resolution, velocities by backward
    differences (or exact), :math:`S(u)` (2), Coulomb friction that opposes the motion and holds
    a slow stage whose drive is below it (never more than the Coulomb level, also when the
    stage reverses within a step), and the exact ZOH step with the input held. The base strain
    :math:`\varepsilon = \tfrac{t}{2} w''(0, t)` (for C4) is exact.
    """

    def __init__(self, cfg: Config, dt: float, x0=None, exact_velocity: bool = False):
        sim = cfg.simulation
        self._cfg = cfg
        self.model = truth_model(cfg)
        self.Ad, Bd = zoh(self.model.A, self.model.B, dt)
        self.Bd = Bd[:, 0]
        self.dt = dt
        self.tip_row = self.model.output("tip_position")
        self.q = sim.sensor_resolution
        self.coulomb = sim.coulomb_friction / cfg.stage.force_constant
        self.stick_velocity = sim.stick_velocity
        self.u_max = cfg.stage.input_limit
        self.exact = exact_velocity
        self._x0 = (np.zeros(self.model.n_states) if x0 is None
                    else np.array(x0, dtype=float))

    @cached_property
    def strain_row(self) -> np.ndarray:
        """:func:`strain_row` of the truth (computed when first asked for: C4 and the plant
        stepped from Python need it, the C fast loops of C3 and ZVD do not)."""
        return strain_row(self._cfg, self.model)

    @cached_property
    def plant(self):
        """The C plant (:class:`flexbeam.runtime.Plant`), built when first stepped or read:
        a run on a C fast loop takes only the arrays above and the start state."""
        from ..runtime import Plant

        return Plant(Ad=self.Ad, Bd=self.Bd, tip_row=self.tip_row, x0=self._x0, quantum=self.q,
                     coulomb=self.coulomb, stick_velocity=self.stick_velocity,
                     input_limit=self.u_max, dt=self.dt, strain_row=self.strain_row,
                     exact_velocity=self.exact)

    @property
    def x(self) -> np.ndarray:
        """The truth state now (a copy)."""
        if "plant" not in self.__dict__:
            return np.array(self._x0)          # the C plant's state before its first step
        return self.plant.x

    @property
    def stuck(self) -> bool:
        """Static friction holds the stage."""
        return self.plant.stuck

    def measure(self, noise=(0.0, 0.0)) -> Measurement:
        """Sensor readings now; ``noise`` (m) is added to the tip and base positions before
        quantisation."""
        strain = self.plant.strain()
        m, _ = self.plant.sense(noise)
        return Measurement(float(m[0]), float(m[1]), float(m[2]), float(m[3]), strain)

    def true_outputs(self) -> tuple[float, float, float, float, float]:
        """(tip position, tip deflection, its rate, base position, base velocity) now."""
        return self.plant.true_outputs()

    def step(self, drive: float) -> None:
        """Advance one sample with ``drive = S(u) + Delta'`` (V) plus the friction."""
        self.plant.advance(drive)

    def saturate(self, u: float) -> float:
        """:math:`S(u)` (2), by the C runtime (``flexbeam_saturate``)."""
        from ..runtime import saturate

        return saturate(u, self.u_max)
