"""Disturbance specs Delta'(t) in volts: constant, step, sine, square, seeded random, adversarial, a file."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Disturbance", "parse_disturbance", "read_disturbance_file", "write_disturbance_file",
           "KINDS", "AMPLITUDE_LIMIT", "FILE_HEADER"]

#: Disturbance kinds.
KINDS = ("none", "constant", "step", "sine", "square", "random", "adversarial", "file")
#: First line of a disturbance file: time (s) from 0 on a uniform grid, Delta' (V), held
#: from each time to the next (zero-order hold) and 0 after the last row plus one period.
FILE_HEADER = "time_s,disturbance_V"
#: Largest amplitude accepted (V): ten times any actuator's range in this toolkit's scope;
#: beyond it a run says nothing and its numbers overflow.
AMPLITUDE_LIMIT = 1000.0


@dataclass(frozen=True)
class Disturbance:
    r"""A disturbance :math:`\Delta'(t)` (V) from a spec string.

    ``none`` | ``constant:A`` | ``step:A@T`` (A from time T) | ``sine:A@F`` (F in Hz) |
    ``square:A@F`` | ``random:A`` (seeded, uniform in [-A, A], a new value every 10 ms) |
    ``adversarial[:A]`` (:math:`|\Delta'| = A` with the sign of :math:`z^TPB`, which pushes
    :math:`V` up; A defaults to the bound d) | ``file:PATH`` (a sampled sequence, see
    :data:`FILE_HEADER`; ``amplitude`` is its largest magnitude and ``parameter`` its period,
    e.g. the counterexample that ``flexbeam design --counterexample`` writes).
    """

    kind: str
    amplitude: float = 0.0
    parameter: float = 0.0
    seed: int = 0
    path: str = ""
    values: tuple = ()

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
        if self.kind == "file" and not (np.isfinite(p) and p > 0 and len(self.values) >= 1):
            raise ValueError(f"disturbance file {self.path!r}: needs a period > 0 and at least "
                             f"one value")
        if self.kind == "step" and not (np.isfinite(p) and p >= 0):
            raise ValueError(f"disturbance step time T = {p!r}: must be finite and >= 0 (s)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise ValueError(f"disturbance seed = {self.seed!r}: must be an integer >= 0")

    def check_sample_rate(self, rate: float) -> None:
        """Refuse a periodic disturbance at or above the Nyquist frequency of ``rate`` (Hz),
        which the loop would see as another frequency (aliasing)."""
        if self.kind == "file" and self.parameter < (1.0 - 1e-9) / rate:
            raise ValueError(f"disturbance file {self.path!r}: its period {self.parameter!r} s "
                             f"is shorter than the {rate:g} Hz loop's sample period")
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
        if self.kind == "file":
            return f"file:{self.path}"
        return f"{self.kind}:{self.amplitude!r}@{self.parameter!r}"

    def samples(self, t: np.ndarray) -> np.ndarray:
        """Values at the times ``t`` (0 for the adversarial kind, which the fast loop applies),
        read-only.

        The last array is kept with its times (by value, compared byte for byte): the runs
        of a campaign case with C1, C3 and ZVD ask for the same disturbance at the same
        times (a sine's or square wave's 7500 samples, 0.1 ms)."""
        t = np.asarray(t, dtype=float)
        key = (t.shape, t.tobytes())
        kept = _SAMPLES.get(self)
        if kept is not None and kept[0] == key:
            return kept[1]
        value = np.asarray(self._samples(t), dtype=float)     # a new array of its own
        value.flags.writeable = False
        _SAMPLES.clear()
        _SAMPLES[self] = (key, value)
        return value

    def _samples(self, t: np.ndarray) -> np.ndarray:
        """:meth:`samples` computed."""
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
        if self.kind == "file":
            v = np.asarray(self.values, dtype=float)
            idx = np.floor(t / p + 1e-9).astype(np.int64)
            inside = (idx >= 0) & (idx < v.size)
            return np.where(inside, v[np.clip(idx, 0, v.size - 1)], 0.0)
        raise ValueError(self.kind)


#: :meth:`Disturbance.samples`' last ``(times, values)``, by disturbance.
_SAMPLES: dict = {}


def write_disturbance_file(path, values, period: float) -> None:
    """Write ``values`` (V, one per ``period`` s from t = 0) as a disturbance file,
    atomically."""
    from ..files import atomic_write

    v = np.asarray(values, dtype=float)
    lines = [FILE_HEADER] + [f"{k * float(period)!r},{float(x)!r}" for k, x in enumerate(v)]
    with atomic_write(path) as fh:
        fh.write("\n".join(lines) + "\n")


def read_disturbance_file(path, seed: int = 0) -> Disturbance:
    """Read a disturbance file (:data:`FILE_HEADER`).

    Raises
    ------
    ValueError
        Naming the file, the line and the violated condition (header, two finite numbers
        per line, times from 0 on a uniform grid, magnitudes within the amplitude limit).
    """
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"disturbance file {str(path)!r}: cannot be read ({exc})") from None
    if not lines or lines[0].strip() != FILE_HEADER:
        raise ValueError(f"disturbance file {str(path)!r}: line 1 must be {FILE_HEADER!r}")
    t, v = [], []
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            a, b = float(parts[0]), float(parts[1])
        except ValueError:
            raise ValueError(f"disturbance file {str(path)!r}, line {i}: {line!r} must be "
                             f"two numbers, time_s,disturbance_V") from None
        if not (np.isfinite(a) and np.isfinite(b)):
            raise ValueError(f"disturbance file {str(path)!r}, line {i}: {line!r} is not "
                             f"finite")
        if abs(b) > AMPLITUDE_LIMIT:
            raise ValueError(f"disturbance file {str(path)!r}, line {i}: disturbance {b!r} V "
                             f"exceeds {AMPLITUDE_LIMIT:g} V")
        t.append(a)
        v.append(b)
    if len(t) < 2:
        raise ValueError(f"disturbance file {str(path)!r}: needs at least two rows")
    t = np.asarray(t)
    period = (t[-1] - t[0]) / (len(t) - 1)
    if t[0] != 0.0 or not period > 0 or \
            np.max(np.abs(t - period * np.arange(len(t)))) > 1e-6 * period:
        bad = int(np.argmax(np.abs(t - period * np.arange(len(t))))) + 2
        raise ValueError(f"disturbance file {str(path)!r}, line {bad}: the times must start "
                         f"at 0 and lie on a uniform grid (period {period!r} s)")
    return Disturbance("file", float(np.max(np.abs(v))), float(period), seed=seed,
                       path=str(path), values=tuple(v))


def parse_disturbance(spec: str, bound: float, seed: int = 0) -> Disturbance:
    """Parse a disturbance spec (see :class:`Disturbance`).

    Raises
    ------
    ValueError
        Naming the spec and what is wrong with it.
    """
    if spec.strip().lower().startswith("file:"):
        return read_disturbance_file(spec.strip()[5:], seed=seed)
    text = spec.strip().lower()
    kind, _, rest = text.partition(":")
    form = (f"--disturbance = {spec!r}: must be none, constant:A, step:A@T, sine:A@F, "
            "square:A@F, random:A, adversarial[:A] (A in volts) or file:PATH")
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
