"""Figures: mode shapes (and, with the closed loop, the paper's figures 5-7 and 10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.beam import BeamModes

__all__ = ["plot_mode_shapes"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_mode_shapes(modes: BeamModes, path: str | Path, count: int | None = None) -> Path:
    r"""Draw the normalised mode shapes :math:`\varphi_i(x)` of (3), (5) to ``path``.

    The format follows the suffix (``.png``, ``.svg``, ``.pdf``); missing folders are created.
    """
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    k = modes.count if count is None else min(count, modes.count)
    x = np.linspace(0.0, modes.length, 400)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for i in range(k):
        ax.plot(x, modes.shape(i, x), label=(f"mode {i + 1}: $\\beta$={modes.beta[i]:.4f}, "
                                             f"$\\omega$={modes.omega[i]:.1f} rad/s"))
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("position along the beam x (m)")
    ax.set_ylabel(r"$\varphi_i(x)$  (1/$\sqrt{\mathrm{kg}}$)")
    ax.set_title("Normalised mode shapes of the clamped beam with tip mass")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
