"""The paper's comparison (section VIII.C): C1 and the baselines on one move, with metrics, figures and a report."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from ..config import Config

__all__ = ["Comparison", "compare", "write_comparison", "SETTLING_NOTE"]

#: How the report defines its columns.
SETTLING_NOTE = ("settling: |p_e - p_ed| < 1e-4 m and stays until the next target change "
                 "('never' if it does not); outside X: samples summed over the four constraints")


@dataclass(frozen=True)
class Comparison:
    """Every controller's run and metrics on the same move.

    Attributes
    ----------
    results : dict
        Controller name -> :class:`~flexbeam.simulation.closed_loop.SimulationResult`.
    metrics : dict
        Controller name -> :func:`~flexbeam.analysis.metrics.run_metrics` (per move too).
    labels : dict
        Controller name -> label for tables and figures.
    design : InnerDesign
    notes : list of str
        What the report says about the run (configuration, certificate, definitions).
    fastest : dict
        Baseline name -> :class:`~flexbeam.baselines.fastest.FastestTuning`; the runs of the
        feasible ones are in ``results`` as ``<name>_fastest``.
    """

    results: dict
    metrics: dict
    labels: dict
    design: object
    notes: list = field(default_factory=list)
    fastest: dict = field(default_factory=dict)

    @property
    def summary(self) -> dict:
        """The metrics without the per-move detail (the table's rows)."""
        return {k: {n: v for n, v in m.items() if n != "moves"} for k, m in self.metrics.items()}


def compare(cfg: Config, *, duration: float, target, disturbance, seed: int = 0, law=None,
            design=None, progress: bool = False, description: str = "",
            fastest: bool = True) -> Comparison:
    """Run C1 and every baseline (:data:`~flexbeam.simulation.run.CONTROLLER_NAMES`) on the
    truth plant with the same ``target`` (callable) and ``disturbance``.

    Parameters
    ----------
    law : ExplicitLaw, optional
        C1's outer loop from the explicit law.
    design : InnerDesign, optional
        Default: :func:`~flexbeam.inner.design.design_inner` of ``cfg``.
    description : str
        The move and disturbance as the user gave them, for the report's first note.
    fastest : bool
        Also run the fastest tuning of ZV, ZVD and the jerk-limited move that keeps X on the
        nominal plant (:func:`~flexbeam.baselines.fastest.fastest_tunings`, cached).
    """
    from ..baselines import BASELINES
    from ..inner.design import design_inner
    from ..simulation.run import CONTROLLER_NAMES, simulate
    from .metrics import FLOOR_NOTE, run_metrics

    design = design or design_inner(cfg)
    results, metrics = {}, {}
    names = CONTROLLER_NAMES
    if progress:                 # tqdm's import (importlib.metadata for its version) is 50-70 ms
        from tqdm import tqdm

        names = tqdm(CONTROLLER_NAMES, desc="compare", leave=False)
    for name in names:
        r = simulate(cfg, name, duration=duration, target=target, disturbance=disturbance,
                     design=design, seed=seed, law=law)
        results[name] = r
        metrics[name] = run_metrics(r, cfg)
    labels = {"c1": "C1 two-loop (this paper)"}
    labels.update({k: v.label for k, v in BASELINES.items()})
    notes = [f"configuration {cfg.source}; {description}{'; ' if description else ''}"
             f"{duration:g} s; inner loop {design.sample_rate:g} Hz, outer period "
             f"{cfg.outer.period:g} s; truth plant {cfg.simulation.truth_modes} modes",
             f"C1 certified (Lemma 1, continuous time): {design.certified}; reference budget "
             f"{design.reference_input_limit:.4g} V; sampled at {design.sample_rate:g} Hz: "
             f"{'certified' if design.sampled_certified else 'not certified'} (V reaches "
             f"{design.sampled.ratio:.3g} c2 with {design.sampled.worst_disturbance}; "
             f"docs/paper-notes.md N20)",
             SETTLING_NOTE, FLOOR_NOTE]
    tunings = (_fastest_rows(cfg, design, duration, target, disturbance, seed, results,
                             metrics, labels, notes) if fastest else {})
    return Comparison(results=results, metrics=metrics, labels=labels, design=design,
                      notes=notes, fastest=tunings)


def _fastest_rows(cfg, design, duration, target, disturbance, seed, results, metrics, labels,
                  notes) -> dict:
    """Search (or read from the cache) the fastest tunings and add their runs on this move."""
    from ..baselines.fastest import fastest_tunings, moves_of, scaled_controller
    from ..simulation.run import simulate_baseline
    from .metrics import run_metrics

    moves = moves_of(target, duration, 1.0 / design.sample_rate)
    if not moves:
        return {}
    tunings = fastest_tunings(cfg, moves, design=design)
    for n, ft in tunings.items():
        if ft.feasible:
            c = scaled_controller(n, ft.scale)
            r = simulate_baseline(cfg, c, duration=duration, target=target,
                                  disturbance=disturbance, design=design, noise_seed=seed)
            results[c.name], metrics[c.name], labels[c.name] = r, run_metrics(r, cfg), c.label
    notes.append("fastest in X: each move's limits (v, a, j) scaled to (s v, s^2 a, s^3 j), s "
                 "the largest time scale found by bisection for which every move of this target "
                 "stays inside X on the nominal plant (no disturbance; "
                 "flexbeam.baselines.fastest): "
                 + "; ".join(f"{n} s = {ft.scale:.3g} ({ft.evaluations} runs, "
                             f"{ft.wall_time_s:.2f} s{', cached' if ft.cached else ''})"
                             for n, ft in tunings.items()))
    return tunings


def write_comparison(comparison: Comparison, cfg: Config, out: Path, *,
                     figures=None) -> list:
    """Write ``metrics.json``, ``metrics.csv``, ``fastest.json`` (the fastest tunings, when
    searched), the figures and ``report.html`` into ``out`` (each file atomically); return the
    figure files.

    Parameters
    ----------
    figures : FigureProcess, optional
        A :class:`~flexbeam.analysis.figures.FigureProcess` started for ``out`` (before the
        runs): it draws the figures while the metrics are written here. Default: drawn here
        (:func:`~flexbeam.analysis.figures.comparison_figures`).
    """
    from ..files import atomic_write
    from .figures import comparison_figures
    from .report import equal_safety_html, write_csv, write_html

    out = Path(out)
    if figures is not None:
        figures.send(comparison.results)
    with atomic_write(out / "metrics.json") as fh:
        fh.write(json.dumps(comparison.metrics, indent=1))
    if comparison.fastest:
        from dataclasses import asdict

        with atomic_write(out / "fastest.json") as fh:
            fh.write(json.dumps({k: asdict(v) for k, v in comparison.fastest.items()}, indent=1))
    summary = comparison.summary
    write_csv(summary, out / "metrics.csv")
    figs = (figures.wait() if figures is not None
            else comparison_figures(comparison.results, cfg, out))
    write_html(summary, comparison.labels, figs, out / "report.html",
               "flexbeam: the paper's comparison", comparison.notes,
               sections=[equal_safety_html(comparison.fastest, summary, comparison.labels)])
    return figs
