"""Disturbance specs Delta'(t) in volts: constant, step, sine, square, seeded random, adversarial."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Disturbance", "parse_disturbance"]


@dataclass(frozen=True)
class Disturbance:
    r"""A disturbance :math:`\Delta'(t)` (V) from a spec string.

    ``none`` | ``constant:A`` | ``step:A@T`` (A from time T) | ``sine:A@F`` (F in Hz) |
    ``square:A@F`` | ``random:A`` (seeded, uniform in [-A, A], a new value every 10 ms) |
    ``adversarial[:A]`` (:math:`|\Delta'| = A` with the sign of :math:`z^TPB`, which pushes
    :math:`V` up; A defaults to the bound d).
    """

    kind: str
    amplitude: float = 0.0
    parameter: float = 0.0
    seed: int = 0

    @property
    def adversarial(self) -> float:
        return self.amplitude if self.kind == "adversarial" else 0.0

    @property
    def spec(self) -> str:
        """The spec string that :func:`parse_disturbance` turns back into this disturbance."""
        if self.kind == "none":
            return "none"
        if self.kind in ("constant", "random", "adversarial"):
            return f"{self.kind}:{self.amplitude!r}"
        return f"{self.kind}:{self.amplitude!r}@{self.parameter!r}"

    def samples(self, t: np.ndarray) -> np.ndarray:
        """Values at the times ``t`` (0 for the adversarial kind, which the fast loop applies)."""
        t = np.asarray(t, dtype=float)
        A, p = self.amplitude, self.parameter
        if self.kind in ("none", "adversarial"):
            return np.zeros_like(t)
        if self.kind == "constant":
            return np.full_like(t, A)
        if self.kind == "step":
            return np.where(t >= p, A, 0.0)
        if self.kind == "sine":
            return A * np.sin(2 * np.pi * p * t)
        if self.kind == "square":
            return A * np.where(np.sin(2 * np.pi * p * t) >= 0, 1.0, -1.0)
        if self.kind == "random":
            idx = np.floor(t / 0.01).astype(np.int64)
            rng = np.random.default_rng(self.seed)
            table = rng.uniform(-A, A, int(idx.max(initial=0)) + 1)
            return table[idx]
        raise ValueError(self.kind)


def parse_disturbance(spec: str, bound: float, seed: int = 0) -> Disturbance:
    """Parse a disturbance spec (see :class:`Disturbance`).

    Raises
    ------
    ValueError
        Naming the spec and what is wrong with it.
    """
    text = spec.strip().lower()
    kind, _, rest = text.partition(":")
    try:
        if kind == "none" and not rest:
            return Disturbance("none")
        if kind == "adversarial":
            return Disturbance("adversarial", float(rest) if rest else float(bound))
        if kind in ("constant", "random"):
            return Disturbance(kind, float(rest), seed=seed)
        if kind in ("step", "sine", "square"):
            a, _, b = rest.partition("@")
            return Disturbance(kind, float(a), float(b), seed=seed)
    except ValueError:
        pass
    raise ValueError(f"--disturbance = {spec!r}: must be none, constant:A, step:A@T, sine:A@F, "
                     "square:A@F, random:A or adversarial[:A] (A in volts)")
