"""State space (8)-(10) of the stage and beam for l modes, built from the matrices of (6)."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..config import Config
from ..linalg import expm
from .beam import BeamModes, beam_modes

__all__ = ["OUTPUT_NAMES", "StateSpaceModel", "state_space", "zoh"]

#: Output rows of :attr:`StateSpaceModel.outputs`, in order.
OUTPUT_NAMES = ("tip_position", "tip_deflection", "tip_deflection_rate", "base_position",
                "base_velocity")


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Exact zero-order-hold discretisation.

    .. math::

        \begin{bmatrix} A_d & B_d \\ 0 & I \end{bmatrix}
        = \exp\left(\begin{bmatrix} A & B \\ 0 & 0 \end{bmatrix} \Delta t\right)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    key = (A.shape, B.shape, A.tobytes(), B.tobytes(), float(dt))
    pair = _ZOH.get(key)
    if pair is None:
        n, m = B.shape
        M = np.zeros((n + m, n + m))
        M[:n, :n], M[:n, n:] = A, B
        E = expm(M * dt)
        pair = (E[:n, :n], E[:n, n:])
        for a in pair:
            a.flags.writeable = False
        _ZOH[key] = pair
        if len(_ZOH) > _ZOH_SIZE:
            _ZOH.popitem(last=False)
    else:
        _ZOH.move_to_end(key)
    return pair


#: :func:`zoh` remembers its last pairs by the bytes of ``A``, ``B`` and ``dt`` (read-only
#: arrays, shared): a campaign case discretises the same design model, and its truth once
#: per controller.
_ZOH: OrderedDict = OrderedDict()
_ZOH_SIZE = 64


@dataclass(frozen=True)
class StateSpaceModel:
    r"""Linear model (8) with state :math:`x = [q_1, \dot q_1, \dots, q_l, \dot q_l, p_b, \dot p_b]`.

    .. math::

        \dot x = A x + B\,(S(u) + \Delta'), \qquad p_e = C x, \qquad \Delta' = -\Delta / k

    The input :math:`u` and the disturbance :math:`\Delta'` are in volts.

    Attributes
    ----------
    A : ndarray, (2l+2, 2l+2)
    B : ndarray, (2l+2, 1)
    C : ndarray, (1, 2l+2)
        Tip position row :math:`[\varphi_1(L), 0, \dots, \varphi_l(L), 0, 1, 0]`.
    outputs : ndarray, (5, 2l+2)
        Rows for :data:`OUTPUT_NAMES`: tip position :math:`p_e`, tip deflection :math:`w(L)`,
        its rate, base position :math:`p_b`, base velocity.
    mass, damping, stiffness : ndarray
        The matrices of (6) in the coordinates :math:`[q; p_b]`.
    force : ndarray
        Generalised force per volt, :math:`[0, \dots, 0, k]`.
    modes : BeamModes
        The modal data the model was built from.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    outputs: np.ndarray
    mass: np.ndarray
    damping: np.ndarray
    stiffness: np.ndarray
    force: np.ndarray
    modes: BeamModes

    @property
    def n_modes(self) -> int:
        return self.modes.count

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def output(self, name: str) -> np.ndarray:
        """Row vector of output ``name`` (one of :data:`OUTPUT_NAMES`)."""
        return self.outputs[OUTPUT_NAMES.index(name)]

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ZOH pair :math:`(A_d, B_d)` for sample period ``dt``."""
        return zoh(self.A, self.B, dt)

    def to_control(self):
        """Export as ``control.StateSpace`` with all :data:`OUTPUT_NAMES` rows.

        Requires the optional extra ``flexbeam[control]`` (python-control).
        """
        try:
            import control
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_control() needs python-control: pip install 'flexbeam[control]'"
                              ) from exc
        n = self.n_states
        states = []
        for i in range(self.n_modes):
            states += [f"q{i + 1}", f"q{i + 1}_dot"]
        states += ["p_b", "p_b_dot"]
        return control.ss(self.A, self.B, self.outputs, np.zeros((len(OUTPUT_NAMES), 1)),
                          inputs=["u"], outputs=list(OUTPUT_NAMES), states=states[:n])


def state_space(config: Config, modes: int | None = None) -> StateSpaceModel:
    r"""Build the state space (8) for ``modes`` modes (default ``config.modes``) from (6).

    With :math:`\mathbf{M} = \begin{bmatrix} I & M_q \\ M_q^T & M_b\end{bmatrix}`,
    :math:`\mathbf{D} = \operatorname{diag}(C_\xi, b)`, :math:`\mathbf{K} =
    \operatorname{diag}(K_\omega, 0)` and the force :math:`f = [0; k]` on the stage row,

    .. math::

        \ddot{\eta} = \mathbf{M}^{-1}(f\,u - \mathbf{D}\dot\eta - \mathbf{K}\eta),
        \qquad \eta = [q; p_b]

    which, interleaved into :math:`x`, equals (10) (with :math:`a_{2i,l+2}` read as
    :math:`a_{2i,2l+2}`; see ``docs/paper-notes.md``).
    """
    l = config.modes if modes is None else modes
    if l < 1:
        raise ValueError(f"modes = {l!r}: must be >= 1")
    return _state_space(config.beam, config.stage, int(l))


@lru_cache(maxsize=64)
def _state_space(beam, stage, l: int) -> StateSpaceModel:
    """:func:`state_space`, remembered for the (frozen, hashable) beam and stage, as
    :func:`~flexbeam.model.beam.beam_modes` is: a campaign case asks for its truth and the
    nominal model several times. The arrays are read-only (shared)."""
    model = state_space_from_modes(beam_modes(beam, stage, l), stage.force_constant,
                                   stage.viscous_friction)
    for a in (model.A, model.B, model.C, model.outputs, model.mass, model.damping,
              model.stiffness, model.force):
        a.flags.writeable = False
    return model


def state_space_from_modes(bm: BeamModes, force_constant: float, viscous_friction: float
                           ) -> StateSpaceModel:
    """Build :class:`StateSpaceModel` from precomputed :class:`BeamModes`."""
    l = bm.count
    nq = l + 1
    Mm = np.eye(nq)
    Mm[:l, l] = bm.Mq
    Mm[l, :l] = bm.Mq
    Mm[l, l] = bm.Mb
    D = np.diag(np.r_[2.0 * bm.damping * bm.omega, viscous_friction])
    Kst = np.diag(np.r_[bm.omega**2, 0.0])
    f = np.zeros(nq)
    f[l] = force_constant
    Minv = np.linalg.inv(Mm)
    acc_pos, acc_vel, acc_u = -Minv @ Kst, -Minv @ D, Minv @ f
    n = 2 * nq
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    for r in range(nq):
        A[2 * r, 2 * r + 1] = 1.0
        A[2 * r + 1, 0::2] = acc_pos[r]
        A[2 * r + 1, 1::2] = acc_vel[r]
        B[2 * r + 1, 0] = acc_u[r]
    outputs = np.zeros((len(OUTPUT_NAMES), n))
    outputs[0, 0:2 * l:2] = bm.phi_tip
    outputs[0, 2 * l] = 1.0
    outputs[1, 0:2 * l:2] = bm.phi_tip
    outputs[2, 1:2 * l:2] = bm.phi_tip
    outputs[3, 2 * l] = 1.0
    outputs[4, 2 * l + 1] = 1.0
    return StateSpaceModel(A=A, B=B, C=outputs[0:1].copy(), outputs=outputs, mass=Mm, damping=D,
                           stiffness=Kst, force=f, modes=bm)
