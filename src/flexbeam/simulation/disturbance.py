"""Disturbance specs Delta'(t) in volts: constant, step, sine, square, seeded random, adversarial."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Disturbance", "parse_disturbance", "KINDS", "AMPLITUDE_LIMIT"]

#: Disturbance kinds.
KINDS = ("none", "constant", "step", "sine", "square", "random", "adversarial")
#: Largest amplitude accepted (V): ten times any actuator's range in this toolkit's scope;
#: beyond it a run says nothing and its numbers overflow.
AMPLITUDE_LIMIT = 1000.0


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

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"disturbance kind = {self.kind!r}: must be one of "
                             f"{', '.join(KINDS)}")
        A, p = self.amplitude, self.parameter
        if not (isinstance(A, (int, float)) and np.isfinite(A) and 0 <= A <= AMPLITUDE_LIMIT):
            raise ValueError(f"disturbance amplitude A = {A!r}: must be finite, in "
                             f"[0, {AMPLITUDE_LIMIT:g}] V (the sign is the shape's)")
        if self.kind in ("sine", "square") and not (np.isfinite(p) and p > 0):
            raise ValueError(f"disturbance frequency F = {p!r}: must be finite and > 0 (Hz)")
        if self.kind == "step" and not (np.isfinite(p) and p >= 0):
            raise ValueError(f"disturbance step time T = {p!r}: must be finite and >= 0 (s)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f"disturbance seed = {self.seed!r}: must be an integer >= 0")

    def check_sample_rate(self, rate: float) -> None:
        """Refuse a periodic disturbance at or above the Nyquist frequency of ``rate`` (Hz),
        which the loop would see as another frequency (aliasing)."""
        if self.kind in ("sine", "square") and not self.parameter < rate / 2:
            raise ValueError(f"disturbance frequency F = {self.parameter!r} Hz: must be below "
                             f"the Nyquist frequency {rate / 2:g} Hz of the {rate:g} Hz loop")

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
    form = (f"--disturbance = {spec!r}: must be none, constant:A, step:A@T, sine:A@F, "
            "square:A@F, random:A or adversarial[:A] (A in volts)")
    try:
        if kind == "none" and not rest:
            args = ("none",)
        elif kind == "adversarial":
            args = ("adversarial", float(rest) if rest else float(bound))
        elif kind in ("constant", "random"):
            args = (kind, float(rest))
        elif kind in ("step", "sine", "square"):
            a, at, b = rest.partition("@")
            if not at:
                raise ValueError
            args = (kind, float(a), float(b))
        else:
            raise ValueError
    except ValueError:
        raise ValueError(form) from None
    try:
        return Disturbance(*args, seed=seed)
    except ValueError as exc:
        raise ValueError(f"--disturbance = {spec!r}: {exc}") from None
