"""The plan as an exact piecewise-affine function of the move length (outer/rest_moves.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexbeam.config import load_config
from flexbeam.inner.design import design_inner
from flexbeam.outer.rest_moves import plan_pieces
from flexbeam.outer.setup import planner_for

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def planner():
    cfg = load_config(ROOT / "configs" / "hiwin-certified.toml")
    return planner_for(cfg, design=design_inner(cfg))[0]


@pytest.mark.parametrize("lo,hi", [(1e-6, 3e-3), (0.2, 0.206)])
def test_pieces_are_the_planners_plans(planner, lo, hi):
    """Seeded lengths inside [lo, hi]: each lies in one piece, whose affine law equals the
    planner's least-effort minimum-time plan there (same horizon, 1e-7 V); the pieces tile the
    range in order, but for steps of 1e-9 m where the planner is asked again (a horizon
    change or a degenerate point: at most one per piece)."""
    pieces, gap = plan_pieces(planner, hi, s_min=lo)
    assert pieces[0].s0 == lo and pieces[-1].s1 == pytest.approx(hi)
    assert all(a.s1 <= b.s0 + 1e-15 for a, b in zip(pieces, pieces[1:]))
    changes = sum(a.horizon != b.horizon for a, b in zip(pieces, pieces[1:]))
    assert changes > 0 and 0 <= gap <= 1.01e-9 * len(pieces)
    rng = np.random.default_rng(11)
    x0 = planner.grid.rest_state(0.0)
    for s in rng.uniform(lo, hi, 25):
        p = next(q for q in pieces if q.s0 <= s <= q.s1)
        u = planner.minimum_time(x0, s)
        w = (s - p.s0) / (p.s1 - p.s0) if p.s1 > p.s0 else 0.0
        assert len(u) == p.horizon
        assert np.max(np.abs(u - (p.u0 + w * (p.u1 - p.u0)))) < 1e-7
