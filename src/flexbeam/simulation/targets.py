"""Target specs p_ed(t): the paper's square wave, steps, constants."""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["parse_target", "constant_target", "square_target"]


def constant_target(p: float) -> Callable[[float], float]:
    """:math:`p_{ed}(t) = p`; ``.samples(t)`` gives it on an array of times at once and
    ``.positions`` is ``(p,)``."""
    p = float(p)

    def constant(t, p=p):
        return p
    constant.positions = (p,)
    constant.samples = lambda t: np.full(np.shape(t), p)
    return constant


def square_target(p0: float, p1: float, h: float) -> Callable[[float], float]:
    """:math:`p_{ed}(t) = p_1` on :math:`[2kh, (2k+1)h)`, else :math:`p_0`; ``.samples(t)``
    is the same on an array (numpy's ``%`` is Python's on floats: the same values, bit for
    bit) and ``.positions`` is ``(p0, p1)``."""
    p0, p1, h = float(p0), float(p1), float(h)

    def square(t, p0=p0, p1=p1, h=h):
        return p1 if (t % (2 * h)) < h else p0
    square.positions = (p0, p1)
    square.samples = lambda t: np.where(np.asarray(t, dtype=float) % (2 * h) < h, p1, p0)
    return square


def parse_target(spec: str) -> Callable[[float], float]:
    """``square:P0,P1@H`` (P0 and P1 alternate every H s, starting at P1), ``step:P`` or ``P``.

    Raises
    ------
    ValueError
        Naming the spec.
    """
    text = spec.strip().lower()
    try:
        if text.startswith("square:"):
            body, _, half = text[7:].partition("@")
            p0, p1 = (float(v) for v in body.split(","))
            h = float(half)
            if not (np.isfinite(h) and h > 0 and np.isfinite(p0) and np.isfinite(p1)):
                raise ValueError
            return square_target(p0, p1, h)
        if text.startswith("step:"):
            text = text[5:]
        p = float(text)
        if not np.isfinite(p):
            raise ValueError
        return constant_target(p)
    except ValueError:
        raise ValueError(f"--target = {spec!r}: must be square:P0,P1@H, step:P or a position P "
                         "(m)") from None
