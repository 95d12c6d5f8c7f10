"""The identification report: Bode plots of data against fit, residuals, and a page."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..analysis.figures import _pyplot, _write_figure
from ..files import atomic_write
from .result import Identification

__all__ = ["write_report"]


def _bode(ident: Identification, path: Path) -> None:
    plt = _pyplot()
    fr = ident.responses["base_to_tip"]
    fit = ident.modal.response(fr.omega)
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax[0].loglog(fr.frequency, np.abs(fr.value), ".", ms=2, label="data (H1, periodic)")
    ax[0].fill_between(fr.frequency, np.maximum(np.abs(fr.value) - 2 * fr.std,
                                                np.abs(fr.value) / 10),
                       np.abs(fr.value) + 2 * fr.std, alpha=0.3, label="data +- 2 sigma")
    ax[0].loglog(fr.frequency, np.abs(fit), "-", lw=1, label=f"{ident.modal.modes}-mode fit")
    ax[0].set_ylabel("|W / P_b|")
    ax[0].legend(fontsize=8)
    ax[1].semilogx(fr.frequency, np.degrees(np.angle(fr.value)), ".", ms=2)
    ax[1].semilogx(fr.frequency, np.degrees(np.angle(fit)), "-", lw=1)
    ax[1].set_ylabel("phase (deg)")
    ax[1].set_xlabel("frequency (Hz)")
    fig.suptitle("base position -> tip deflection (the clamped modes)")
    _write_figure(fig, path, 120)
    plt.close(fig)


def _inputs(ident: Identification, path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for a, key, lab in ((ax[0], "input_to_base", "|P_b / U| (m/V)"),
                        (ax[1], "input_to_tip", "|W / U| (m/V)")):
        fr = ident.responses[key]
        a.loglog(fr.frequency, np.abs(fr.value), ".", ms=2)
        a.set_ylabel(lab)
    ax[1].set_xlabel("frequency (Hz)")
    fig.suptitle("input -> base, input -> tip deflection (plant, closed-loop data)")
    _write_figure(fig, path, 120)
    plt.close(fig)


def _residuals(ident: Identification, path: Path) -> None:
    plt = _pyplot()
    fr = ident.responses["base_to_tip"]
    e = (fr.value - ident.modal.response(fr.omega)) / fr.std
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.semilogx(fr.frequency, np.abs(e), ".", ms=2)
    ax.axhline(2.0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("|G - fit| / sigma")
    ax.set_title(f"normalised residuals (chi2/nu = {ident.modal.chi2_reduced:.3g})")
    _write_figure(fig, path, 120)
    plt.close(fig)


def write_report(ident: Identification, folder: str | Path) -> Path:
    """Write ``bode.png``, ``inputs.png``, ``residuals.png`` and ``index.md`` (a table of
    every estimate with its interval) to ``folder``; returns the page's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _bode(ident, folder / "bode.png")
    _inputs(ident, folder / "inputs.png")
    _residuals(ident, folder / "residuals.png")
    lines = [f"# Identification of {ident.source}", "",
             f"{ident.interval_text[0].upper()}{ident.interval_text[1:]}. Modal fit: "
             f"{ident.modal.lines} lines, "
             f"chi2/nu = {ident.modal.chi2_reduced:.3g}; stage fit: {ident.stage.samples} "
             f"samples below {ident.stage.cutoff:.3g} Hz.", "",
             "| mode | omega (rad/s) | zeta | participation phi(L) Mq |", "|---|---|---|---|"]
    for i, (w, z, r) in enumerate(zip(ident.omega, ident.zeta, ident.participation)):
        lines.append(f"| {i + 1} | {w.value:.6g} [{w.low:.6g}, {w.high:.6g}] | {z.value:.4g} "
                     f"[{z.low:.4g}, {z.high:.4g}] | {r.value:.4g} [{r.low:.4g}, "
                     f"{r.high:.4g}] |")
    lines += ["", "| stage | value | interval |", "|---|---|---|"]
    for name, unit in (("k_over_mass", "m/(V s^2)"), ("b_over_mass", "1/s"),
                       ("coulomb_over_mass", "m/s^2")):
        e = getattr(ident, name)
        lines.append(f"| {name} ({unit}) | {e.value:.6g} | [{e.low:.6g}, {e.high:.6g}] |")
    lines += ["", "![base to tip](bode.png)", "", "![residuals](residuals.png)", "",
              "![inputs](inputs.png)", ""]
    page = folder / "index.md"
    with atomic_write(page) as fh:
        fh.write("\n".join(lines))
    return page
