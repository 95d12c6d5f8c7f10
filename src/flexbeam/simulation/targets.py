"""Target specs p_ed(t): the paper's square wave, steps, constants."""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["parse_target"]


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
            def square(t, p0=p0, p1=p1, h=h):
                return p1 if (t % (2 * h)) < h else p0
            square.positions = (p0, p1)
            return square
        if text.startswith("step:"):
            text = text[5:]
        p = float(text)
        if not np.isfinite(p):
            raise ValueError
        def constant(t, p=p):
            return p
        constant.positions = (p,)
        return constant
    except ValueError:
        raise ValueError(f"--target = {spec!r}: must be square:P0,P1@H, step:P or a position P "
                         "(m)") from None
