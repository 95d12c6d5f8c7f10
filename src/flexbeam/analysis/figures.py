"""Figures: mode shapes (and, with the closed loop, the paper's figures 5-7 and 10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.beam import BeamModes

__all__ = ["plot_mode_shapes", "plot_plan", "comparison_figures"]


def _write_figure(fig, path, dpi: int) -> None:
    """Write a figure atomically (a temporary file renamed), in the format of its suffix."""
    from ..files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=path.suffix.lstrip(".").lower() or "png", dpi=dpi)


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
    _write_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def plot_plan(plan, grid, path: str | Path) -> Path:
    """Plot a time-optimal plan: u_r and the four constrained outputs against X'."""
    from ..config import CONSTRAINED_OUTPUTS

    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t, y = grid.dense_outputs(plan.x[0], plan.u, per_step=20)
    fig, axes = plt.subplots(5, 1, figsize=(7, 9), sharex=True, constrained_layout=True)
    tu = np.arange(plan.steps + 1) * plan.sample_period
    axes[0].step(tu, np.r_[plan.u, plan.u[-1:] if plan.steps else [0.0]], where="post")
    axes[0].axhline(grid.budget, color="r", ls="--", lw=0.8)
    axes[0].axhline(-grid.budget, color="r", ls="--", lw=0.8)
    axes[0].set_ylabel("$u_r$ (V)")
    units = ["m", "m/s", "m", "m/s"]
    for i, name in enumerate(CONSTRAINED_OUTPUTS):
        ax = axes[i + 1]
        ax.plot(t, y[:, i])
        ax.axhline(grid.raw_upper[i], color="r", ls="--", lw=0.8)
        ax.axhline(grid.raw_lower[i], color="r", ls="--", lw=0.8)
        ax.set_ylabel(f"{name.replace('_', ' ')}\n({units[i]})", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"time-optimal reference: t_f = {plan.t_f:.3f} s, status {plan.status}")
    _write_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


COLORS = {"c1": "C0", "c2": "C1", "c3": "C2", "c4": "C3", "zv": "C4", "zvd": "C5", "ruckig": "C6"}


def _save(fig, out: Path, stem: str) -> list[Path]:
    paths = []
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        _write_figure(fig, p, dpi=110)
        paths.append(p)
    return paths


def comparison_figures(results: dict, cfg, out: str | Path, transient: float = 1.5) -> list[Path]:
    """The paper's figures 5 (tip positions), 6 (inputs), 7 (deflections) for all controllers,
    and 10 (C1's constrained outputs against X), as PNG and SVG in ``out``."""
    plt = _pyplot()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for name, r in results.items():
        ax.plot(r.t, r.log["tip_position"], label=name.upper(), color=COLORS.get(name), lw=1)
    first = next(iter(results.values()))
    ax.plot(first.t, first.log["target"], "k--", lw=0.8, label="target")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tip position $p_e$ (m)")
    ax.set_title("Fig. 5: tip positions")
    ax.legend(ncol=4, fontsize=8)
    paths += _save(fig, out, "fig5_tip_positions")
    plt.close(fig)
    for key, stem, title, unit in (("u", "fig6_inputs", "Fig. 6: control inputs", "u (V)"),
                                   ("tip_deflection", "fig7_deflections",
                                    "Fig. 7: beam deflections", "w(L) (m)")):
        fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
        for name, r in results.items():
            m = r.t <= transient
            ax.plot(r.t[m], r.log[key][m], label=name.upper(), color=COLORS.get(name), lw=1)
        if key == "tip_deflection":
            lo, hi = cfg.constraints.state.bounds("tip_deflection")
            ax.axhline(lo, color="r", ls="--", lw=0.8)
            ax.axhline(hi, color="r", ls="--", lw=0.8, label="X")
        else:
            ax.axhline(cfg.stage.input_limit, color="r", ls="--", lw=0.8, label="$u_M$")
            ax.axhline(-cfg.stage.input_limit, color="r", ls="--", lw=0.8)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(unit)
        ax.set_title(title + " (transient)")
        ax.legend(ncol=4, fontsize=8)
        paths += _save(fig, out, stem)
        plt.close(fig)
    if "c1" in results:
        from ..config import CONSTRAINED_OUTPUTS

        r = results["c1"]
        m = r.t <= transient
        fig, axes = plt.subplots(4, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
        units = ["m", "m/s", "m", "m/s"]
        for ax, k, unit in zip(axes, CONSTRAINED_OUTPUTS, units):
            ax.plot(r.t[m], r.log[k][m], color="C0", lw=1)
            lo, hi = cfg.constraints.state.bounds(k)
            plo, phi = cfg.constraints.reference.bounds(k)
            ax.axhline(lo, color="r", ls="--", lw=0.8)
            ax.axhline(hi, color="r", ls="--", lw=0.8)
            ax.axhline(plo, color="orange", ls=":", lw=0.8)
            ax.axhline(phi, color="orange", ls=":", lw=0.8)
            ax.set_ylabel(f"{k.replace('_', ' ')}\n({unit})", fontsize=8)
        axes[0].set_title("Fig. 10: C1's constrained outputs, X (red) and X' (orange)")
        axes[-1].set_xlabel("time (s)")
        paths += _save(fig, out, "fig10_c1_constraints")
        plt.close(fig)
    return paths
