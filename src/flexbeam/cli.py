"""Command line: flexbeam model | design | plan | explicit | simulate | compare | campaign |
export | fmu | excite | identify."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

import numpy as np

from .config import ConfigError, load_config
from .inner.design import DesignError

__all__ = ["main", "run", "UsageError"]


class UsageError(ValueError):
    """A command-line argument violates a condition (exit code 2)."""


#: Longest simulation a command accepts (s).
MAX_DURATION = 3600.0


def _positive_int(name):
    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} = {text!r}: must be an integer") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"{name} = {v}: must be >= 1")
        return v
    return parse


#: Figure formats the plotting commands write.
PLOT_FORMATS = (".png", ".pdf", ".svg")


def _plot_path(text: str | None) -> Path | None:
    """``--plot FILE``: a .png/.pdf/.svg path (``.png`` added when there is no suffix), whose
    folder exists; checked before any computation."""
    if text is None:
        return None
    p = Path(text)
    if p.suffix == "":
        p = p.with_suffix(".png")
    if p.suffix.lower() not in PLOT_FORMATS:
        raise UsageError(f"--plot = {text!r}: the format {p.suffix!r} must be one of "
                         f"{', '.join(PLOT_FORMATS)}")
    base = p.parent
    while not base.exists() and base != base.parent:    # the folders are created when plotting
        base = base.parent
    if p.is_dir() or not (base.is_dir() and os.access(base, os.W_OK)):
        raise UsageError(f"--plot = {text!r}: not a writable file path")
    return p


def _check_output_file(text: str, option: str) -> Path:
    """An output file path whose folder exists and is writable; checked before any
    computation."""
    p = Path(text)
    if p.is_dir() or not (p.parent.is_dir() and os.access(p.parent, os.W_OK)):
        raise UsageError(f"{option} = {text!r}: not a writable file path (its folder must "
                         f"exist)")
    return p


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    raise TypeError(type(x))


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, default=_jsonable, allow_nan=False)
    sys.stdout.write("\n")


# ------------------------------------------------------------------------------------- model
def cmd_model(args) -> int:
    from .model import state_space

    cfg = load_config(args.config)
    n = args.modes or cfg.modes
    if n > 40:
        raise UsageError(f"--modes = {n}: must be <= 40")
    model = state_space(cfg, modes=n)
    bm = model.modes
    args.plot = _plot_path(args.plot)
    if args.plot:
        from .analysis.figures import plot_mode_shapes

        plot_mode_shapes(bm, args.plot)
    if args.json:
        _print_json({
            "beta": bm.beta, "omega_theory": bm.omega_theory, "omega": bm.omega,
            "phi_tip": bm.phi_tip, "Mq": bm.Mq, "Mb": bm.Mb,
            "A": model.A, "B": model.B[:, 0], "C": model.C[0],
        })
        return 0
    print(f"flexbeam model: {args.config}, {n} mode(s)")
    print(f"  rho = {cfg.beam.linear_density:.6g} kg/m, EI = "
          f"{cfg.beam.youngs_modulus * cfg.beam.second_moment:.6g} N m^2, "
          f"m/(rho L) = {cfg.beam.tip_mass_ratio:.6g}, M_b = {bm.Mb:.6g} kg")
    print(f"  {'i':>3} {'beta_i':>12} {'omega_th':>12} {'omega':>12} {'xi':>8} "
          f"{'phi_i(L)':>12} {'M_qi':>12}")
    for i in range(n):
        src = "meas" if i < len(cfg.beam.measured_frequencies) else "th"
        print(f"  {i + 1:>3} {bm.beta[i]:12.8f} {bm.omega_theory[i]:12.4f} "
              f"{bm.omega[i]:10.4f}{src:>2} {bm.damping[i]:8.4f} {bm.phi_tip[i]:12.6f} "
              f"{bm.Mq[i]:12.6f}")
    eig = np.linalg.eigvals(model.A)
    eig = eig[np.argsort(np.abs(eig))]
    print("  open-loop eigenvalues of A: " + ", ".join(f"{e.real:.4g}{e.imag:+.4g}j" for e in eig))
    if args.plot:
        print(f"  mode shapes plotted to {args.plot}")
    return 0


# ------------------------------------------------------------------------------------ design
def _pairs(ev) -> list[list[float]]:
    return [[float(e.real), float(e.imag)] for e in np.asarray(ev, dtype=complex)]


def _design_youla(args, cfg):
    """``design --youla OUT.toml``: design the filter, write the config, return it loaded."""
    from .files import atomic_write
    from .inner.youla import DEFAULT_SETTLING, youla_config_text, youla_design

    _check_output_file(args.youla, "--youla")
    if cfg.inner.estimator != "kalman" or cfg.inner.switching != "none":
        raise UsageError(f"--youla needs [inner] estimator = \"kalman\" and switching = "
                         f"\"none\" (the config has {cfg.inner.estimator!r}, "
                         f"{cfg.inner.switching!r})")
    settling = getattr(args, "youla_settling", None)
    if settling is None and args.youla_reference:
        settling = DEFAULT_SETTLING
    if settling is not None and not (settling[0] >= 0 and settling[1] > 0):
        raise UsageError(f"--youla-settling {settling[0]!r} {settling[1]!r}: needs AFTER >= 0 s "
                         f"and BAND > 0 m")
    source = Path(args.config).read_text()

    def write(res):                     # after every accepted step too: a long design's checkpoint
        with atomic_write(args.youla) as f:
            f.write(youla_config_text(source, res))

    res = youla_design(cfg, iterations=args.youla_iterations, reference=args.youla_reference,
                       settling=None if settling is None else tuple(settling),
                       progress=sys.stderr.isatty(), callback=write)
    write(res)
    accepted = sum(1 for h in res.history if h[3])
    print(f"youla design: largest check / limit {res.start:.4g} -> {res.worst:.4g} "
          f"({len(res.history)} iterations, {accepted} accepted; spectral radius "
          f"{res.spectral_radius:.6f}); wrote {args.youla}; its certificate follows",
          file=sys.stderr)
    args.config = args.youla            # what follows reports (and replays) the new config
    return load_config(args.youla)


def cmd_design(args) -> int:
    from .inner.report import design_report

    from .inner.falsify import falsify_on_truth

    from .outer.setup import planner_for

    from dataclasses import replace

    from .inner.moves import move_certificate, move_certificate_text, move_counterexample
    from .inner.peak import certificate_text, counterexample, l1_certificate
    from .simulation.disturbance import write_disturbance_file

    cfg = load_config(args.config)
    if args.limit_horizon < 2:
        raise UsageError(f"--limit-horizon = {args.limit_horizon}: must be >= 2")
    if args.youla:
        cfg = _design_youla(args, cfg)
    if args.counterexample:
        _check_output_file(args.counterexample, "--counterexample")
    if args.move_counterexample:
        _check_output_file(args.move_counterexample, "--move-counterexample")
    rep = design_report(cfg, moves=False)
    d = rep.design
    planner_for(cfg, design=d)          # a design that cannot be planned says so here (exit 2)
    combos = bool(args.combinations)
    l1 = l1_certificate(cfg, d, combinations=combos) if d.estimator is not None else None
    if l1 is not None:
        family = None
        if args.exact_moves:
            from .inner.moves import exact_move_family

            family = exact_move_family(cfg, d, progress=sys.stderr.isatty())
        rep = replace(rep, moves=move_certificate(cfg, d, family=family, l1=l1,
                                                  combinations=combos))
    attack = rep.certified or cfg.inner.switching == "none"    # a linear law: its evidence
    search = falsify_on_truth(cfg, d) if attack else None
    ce = None
    if args.counterexample:
        if d.estimator is None:
            raise UsageError("--counterexample needs [inner] estimator = \"kalman\" (the l1 "
                             "certificate's loop)")
        ce = counterexample(cfg, d)
        write_disturbance_file(args.counterexample, ce.values, ce.period)
    limit = None
    if args.limits:
        from .inner.limits import performance_limit

        limit = performance_limit(cfg, d, horizon=args.limit_horizon)
    mce = None
    if args.move_counterexample:
        if rep.moves is None:
            raise UsageError("--move-counterexample needs [inner] estimator = \"kalman\" (the "
                             "move certificate's loop)")
        mce = move_counterexample(cfg, d, family=rep.moves.family)
        write_disturbance_file(args.move_counterexample, mce.values, mce.period)
    if args.json:
        _print_json({
            "K": d.K, "closed_loop_poles": _pairs(d.closed_loop_poles), "P": d.P, "PB": d.PB,
            "epsilon": d.epsilon, "c1": d.c1, "c2": d.c2, "c2_limit_input": d.c2_limit_input,
            "c2_limit_state": d.c2_limit_state, "reference_input_limit": d.reference_input_limit,
            "steady_state_bound": d.steady_state_bound,
            "sampled_level_ratio": d.sampled.ratio,
            "sampled_certified": d.sampled_certified,
            "sampled_checks": [c.as_dict() for c in d.sampled_certificate.checks],
            "spillover_poles": _pairs(rep.spillover.continuous),
            "spillover_poles_discrete": _pairs(rep.spillover.discrete),
            "certified": rep.certified,
            "checks": [{k: v for k, v in c.as_dict().items() if k in ("name", "value", "limit", "ok")}
                       for c in rep.checks],
            "proposal": None if rep.proposal is None else {
                "epsilon": rep.proposal.epsilon, "c1": rep.proposal.c1, "c2": rep.proposal.c2,
                "reference_input_limit": rep.proposal.reference_input_limit,
                "certified": rep.proposal.certified},
            "truth_search": None if search is None else {
                "passed": search.passed,
                "trials": [t.__dict__ for t in search.trials]},
            "l1_certificate": None if l1 is None else {
                "certified": l1.certified, "checks": [c.as_dict() for c in l1.checks]},
            "move_certificate": None if rep.moves is None else rep.moves.as_dict(),
            "performance_limit": None if limit is None else limit.as_dict(),
            "move_counterexample": None if mce is None else {
                "file": args.move_counterexample, "signal": mce.signal,
                "target": mce.target, "linear_peak": mce.linear_peak, "limit": mce.limit},
            "counterexample": None if ce is None else {
                "file": args.counterexample, "signal": ce.signal,
                "linear_peak": ce.linear_peak, "margin": ce.margin},
        })
    else:
        print(rep.text(args.config))
        if search is not None:
            print(_truth_search_text(cfg, search))
        if l1 is not None:
            print(certificate_text(l1))
        if rep.moves is not None:
            print(move_certificate_text(rep.moves))
        if limit is not None:
            from .inner.limits import performance_limit_text

            print(performance_limit_text(limit))
        if mce is not None:
            dur = mce.lead + 1.5
            print(f"  wrote {args.move_counterexample}: the worst disturbance for {mce.signal} on "
                  f"the move of {mce.distance:.4g} m (nominal truth; linear loop peak "
                  f"{mce.linear_peak:.4g} against X {mce.limit:.4g});\n    replay: flexbeam "
                  f"simulate {args.config} --controller c1 --target {mce.target} --duration "
                  f"{dur:g} --disturbance file:{args.move_counterexample}")
        if ce is not None:
            print(f"  wrote {args.counterexample}: the worst disturbance for {ce.signal} on the "
                  f"nominal truth ({ce.values.size} samples; linear loop peak {ce.linear_peak:.4g} "
                  f"against the margin {ce.margin:.4g});\n    replay: flexbeam simulate "
                  f"{args.config} --controller c1 --target 0 --duration "
                  f"{ce.values.size * ce.period:g} --disturbance file:{args.counterexample}")
    return 0 if rep.certified else 1


def _truth_search_text(cfg, search) -> str:
    """The falsification search on the declared truth, as lines for ``flexbeam design``."""
    n = len(search.trials)
    left_x = sum(t.samples_outside_x > 0 for t in search.trials)
    left_o = sum(t.peak_V_over_c2 > 1.0 for t in search.trials)
    w, o = search.worst_V, search.worst_outside
    est = cfg.inner.estimator
    left_u = sum(t.samples_saturated > 0 for t in search.trials)
    lines = [f"  the loop as it runs ({est}; {cfg.simulation.truth_modes}-mode truth, friction, "
             f"sensors, {cfg.inner.sample_rate:g} Hz), falsification search of {n} runs of "
             f"{search.duration:g} s: " + ("PASSED (not a proof)" if search.passed
                                            else "COUNTEREXAMPLES FOUND"),
             (f"    {left_x} runs leave X, {left_u} saturate the input ({left_o} exceed V = c2, "
              f"which a linear law does not claim)" if search.linear else
              f"    {left_o} runs leave Omega, {left_x} leave X"),
             f"    worst V: {w.peak_V_over_c2:.4g} c2 with {w.disturbance}, frequency scale "
             f"{list(w.scale)}",
             f"    worst X: {o.samples_outside_x} samples outside X, peak |w'| "
             f"{o.peak_tip_deflection_rate:.4g} m/s with {o.disturbance}, frequency scale "
             f"{list(o.scale)}"]
    if all(v == 1.0 for v in o.scale) and o.samples_outside_x:
        lines.append(f"    replay: flexbeam simulate CONFIG --controller c1 --duration "
                     f"{search.duration:g} --target 0.4 --disturbance {o.disturbance}")
    return "\n".join(lines)


# -------------------------------------------------------------------------------------- plan
def _state(text: str, n: int) -> np.ndarray:
    try:
        v = np.array([float(t) for t in text.split(",")])
    except ValueError:
        raise UsageError(f"--from = {text!r}: must be {n} comma-separated numbers") from None
    if v.size != n or not np.all(np.isfinite(v)):
        raise UsageError(f"--from = {text!r}: must be {n} finite comma-separated numbers "
                         f"(q1, q1', ..., p_b, p_b')")
    return v


def cmd_plan(args) -> int:
    from .outer.setup import planner_for

    cfg = load_config(args.config)
    Ts = cfg.outer.sample_period if args.sample_period is None else args.sample_period
    if not 0 < Ts <= cfg.outer.period:
        raise UsageError(f"--sample-period = {Ts!r}: must lie in (0, {cfg.outer.period:g}] s "
                         "(at most the outer period)")
    planner, design = planner_for(cfg, sample_period=Ts)
    if design.switching == "none":
        print("flexbeam: note: a linear inner law (switching = none): its certificate is the "
              "one of the moves, see `flexbeam design`", file=sys.stderr)
    elif not design.certified:
        print("flexbeam: warning: the inner-loop design is not certified; planning with its "
              f"budget {design.reference_input_limit:.6g} V anyway", file=sys.stderr)
    g = planner.grid
    if not g.lower[2] <= args.target <= g.upper[2]:
        raise UsageError(f"--target = {args.target!r}: must lie in X' for the base position, "
                         f"[{g.lower[2]:.6g}, {g.upper[2]:.6g}] (after the inter-sample margin)")
    x0 = _state(args.from_state, g.n) if args.from_state else g.rest_state(0.0)
    plan = planner.solve(x0, args.target)
    t, y = g.dense_outputs(plan.x[0], plan.u, per_step=40)
    from .config import CONSTRAINED_OUTPUTS

    peak = {k: float(np.max(np.abs(y[:, i]))) for i, k in enumerate(CONSTRAINED_OUTPUTS)}
    args.plot = _plot_path(args.plot)
    if args.plot:
        from .analysis.figures import plot_plan

        plot_plan(plan, g, args.plot)
    if args.json:
        _print_json({"t_f": plan.t_f, "steps": plan.steps, "sample_period": plan.sample_period,
                     "solve_time_s": plan.solve_time_s, "status": plan.status,
                     "message": plan.message, "u_r": plan.u, "x_r": plan.x, "peak": peak})
        return _plan_exit(plan)
    print(f"flexbeam plan: {args.config}: x_r(0) = {np.array2string(x0, precision=6)} -> "
          f"p_ed = {args.target:g} m")
    print(f"  status {plan.status}{(' (' + plan.message + ')') if plan.message else ''}")
    print(f"  t_f = {plan.t_f:.4g} s ({plan.steps} steps of {plan.sample_period * 1e3:g} ms), "
          f"|u_r| <= {g.budget:.6g} V, solved in {plan.solve_time_s * 1e3:.2f} ms "
          f"({plan.solves} horizon problems)")
    lo, hi = g.raw_lower, g.raw_upper
    for i, k in enumerate(CONSTRAINED_OUTPUTS):
        lim = max(abs(lo[i]), abs(hi[i]))
        print(f"  peak |{k}| = {peak[k]:.6g} (X' bound {lim:.6g}, {100 * peak[k] / lim:.1f} %)")
    if args.plot:
        print(f"  plotted to {args.plot}")
    return _plan_exit(plan)


#: Exit code of ``flexbeam plan`` when the target cannot be reached and the result is the
#: planner's safe fallback (a brake to rest, or a hold).
EXIT_FALLBACK = 3


def _plan_exit(plan) -> int:
    from .outer.timeoptimal import PlanStatus

    if plan.status in (PlanStatus.FALLBACK_BRAKE, PlanStatus.FALLBACK_HOLD):
        print(f"flexbeam plan: the target is not reachable; the result is the fallback "
              f"{plan.status!r} (exit {EXIT_FALLBACK})", file=sys.stderr)
        return EXIT_FALLBACK
    return 0


# ---------------------------------------------------------------------------------- explicit
def cmd_explicit_build(args) -> int:
    from .outer.explicit import build_explicit_law
    from .outer.setup import planner_for

    cfg = load_config(args.config)
    if args.samples < 0 or args.moves < 0:
        raise UsageError(f"--samples = {args.samples}, --moves = {args.moves}: must be >= 0")
    if args.seed < 0:
        raise UsageError(f"--seed = {args.seed}: must be >= 0")
    if args.samples > 10**7 or args.moves > 10**5:
        raise UsageError(f"--samples = {args.samples}, --moves = {args.moves}: at most 1e7 "
                         "and 1e5")
    out_dir = Path(args.out).parent
    if Path(args.out).is_dir() or not out_dir.exists() and not os.access(
            next(p for p in out_dir.parents if p.exists()), os.W_OK) or (
            out_dir.exists() and not os.access(out_dir, os.W_OK)):
        raise UsageError(f"--out = {args.out!r}: not a writable file path")
    planner, design = planner_for(cfg, sample_period=cfg.outer.period)
    try:
        anchors = tuple(float(t) for t in args.moves_between.split(",")) if args.moves_between else ()
    except ValueError:
        raise UsageError(f"--moves-between = {args.moves_between!r}: must be comma-separated "
                         "positions (m)") from None
    g = planner.grid
    for a in anchors:
        if not g.lower[2] <= a <= g.upper[2]:
            raise UsageError(f"--moves-between: position {a!r} must lie in X' "
                             f"[{g.lower[2]:.6g}, {g.upper[2]:.6g}]")
    meta = {"config": str(args.config), "certified": design.certified,
            "config_text": Path(args.config).read_text()}
    if not args.complete and (args.workers is not None or args.checkpoint is not None
                              or args.scheduler is not None or args.no_reflect):
        raise UsageError("--workers, --scheduler, --checkpoint and --no-reflect: only with "
                         "--complete (the sampled builder runs in one process)")
    if args.complete:
        return _explicit_build_complete(args, planner, anchors, meta)
    law = build_explicit_law(planner, samples=args.samples, trajectory_moves=args.moves,
                             moves_between=anchors, seed=args.seed,
                             progress=sys.stderr.isatty() or args.progress, meta=meta)
    law.save(args.out)
    m = law.meta
    print(f"flexbeam explicit build: {len(law.regions)} regions, {law.storage_bytes()} bytes, "
          f"built in {law.build_time_s:.1f} s from {m['samples']} samples "
          f"({m['infeasible']} infeasible, {m['covered']} already covered, "
          f"{m['degenerate']} degenerate) -> {args.out}")
    return 0


def _explicit_build_complete(args, planner, anchors, meta) -> int:
    """``explicit build --complete``: the partition by facet exploration (issue 13), with
    its size, time, memory, completeness and the infeasible part of the box."""
    import resource

    from .outer.partition import build_complete_law, survey_box

    if args.max_regions is not None and args.max_regions < 1:
        raise UsageError(f"--max-regions = {args.max_regions}: must be >= 1")
    if args.time_limit is not None and not args.time_limit > 0:
        raise UsageError(f"--time-limit = {args.time_limit}: must be > 0")
    if not 0.0 < args.box_scale <= 1.0:
        raise UsageError(f"--box-scale = {args.box_scale}: must lie in (0, 1]")
    if args.survey < 0 or args.survey > 10**6:
        raise UsageError(f"--survey = {args.survey}: must lie in 0..1000000")
    if args.scheduler is not None and not re.fullmatch(r"(tcp|tls)://[^\s/:]+:\d{1,5}",
                                                         args.scheduler):
        raise UsageError(f"--scheduler = {args.scheduler!r}: must be tcp://HOST:PORT")
    if args.checkpoint is not None:
        ck = Path(args.checkpoint)
        if ck.is_dir() or not ck.parent.is_dir() or not os.access(ck.parent, os.W_OK):
            raise UsageError(f"--checkpoint = {args.checkpoint!r}: not a writable file path")
    try:
        law = build_complete_law(planner, progress=sys.stderr.isatty() or args.progress,
                                 max_regions=args.max_regions or 200_000,
                                 time_limit_s=args.time_limit, seed=args.seed,
                                 samples=0, moves_between=anchors, box_scale=args.box_scale,
                                 workers=args.workers or 1, scheduler=args.scheduler,
                                 checkpoint=args.checkpoint, reflect=not args.no_reflect,
                                 meta=meta)
    except (ValueError, ConnectionError, ImportError) as exc:
        raise UsageError(str(exc)) from None
    if args.survey:
        sv = survey_box(law, planner, args.survey, seed=args.seed)
        law.meta["box_survey"] = {k: int(v) for k, v in vars(sv).items()}
    law.save(args.out)
    m = law.meta
    ex = m["exploration"]
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    state = "complete" if m["complete"] else (
        f"INCOMPLETE (stopped: {m['stopped']}, {m['pending_regions']} regions with facets "
        f"not covered)" if m["stopped"] else
        f"INCOMPLETE ({ex['unresolved_pieces']} facet pieces unresolved)")
    print(f"flexbeam explicit build --complete: {len(law.regions)} regions, "
          f"{law.storage_bytes()} bytes, built in {law.build_time_s:.1f} s "
          f"(regions {m['time_regions_s']:.1f} s, search tree {m['time_tree_s']:.1f} s; "
          f"{m['rounds']} rounds on "
          f"{m['workers'] if args.scheduler else str(m['workers']) + ' worker(s)'}"
          f"{', resumed from the checkpoint' if m['resumed'] else ''}), "
          f"peak memory {peak:.0f} MB -> {args.out}")
    print(f"  partition: {state}; horizons {min(m['regions_per_horizon'], default='-')}.."
          f"{max(m['regions_per_horizon'], default='-')}; {ex['critical_regions']} critical "
          f"regions ({ex['dropped_inside_previous']} inside the previous horizon's set, "
          f"{ex['degenerate_sets']} degenerate), {ex['facets']} facets covered")
    if args.survey:
        sv = m["box_survey"]
        print(f"  box ({sv['samples']} seeded samples): {sv['feasible']} feasible "
              f"({sv['located']} located); infeasible: {sv['outside_x']} outside X' (the "
              f"state violates X'), {sv['unreachable']} with no plan within "
              f"{planner.max_horizon} steps; the law answers 'outside the partition' there")
    return 0


def cmd_explicit_check(args) -> int:
    import tomllib

    from .config import parse_config
    from .outer.explicit import ExplicitLaw
    from .outer.law_check import check_explicit_law
    from .outer.setup import planner_for

    if args.seed < 0:
        raise UsageError(f"--seed = {args.seed}: must be >= 0")
    try:
        law = ExplicitLaw.load(args.law)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.config:
        cfg = load_config(args.config)
        text = Path(args.config).read_text()
    else:
        text = law.meta.get("config_text")
        if not isinstance(text, str):
            raise UsageError(f"{args.law}: the law stores no config; give --config")
        cfg = parse_config(tomllib.loads(text), source=f"{args.law} (its config)")
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    workers = args.workers or 1
    try:
        res = check_explicit_law(law, planner, samples=args.samples, seed=args.seed,
                                 progress=sys.stderr.isatty() or args.progress,
                                 workers=workers, config_text=text,
                                 law_bytes=Path(args.law).read_bytes())
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        _print_json(res.as_dict())
        return 0
    print(f"flexbeam explicit check: {args.law}, {res.samples} parameters (seed {res.seed})")
    for k, v in res.as_dict().items():
        if k not in ("samples", "seed"):
            print(f"{k:>20}: {v:.6g}" if isinstance(v, float) else f"{k:>20}: {v}")
    return 0


def cmd_explicit_info(args) -> int:
    from .outer.explicit import ExplicitLaw

    try:
        law = ExplicitLaw.load(args.law)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from .outer.search_tree import tree_cost

    cost = tree_cost(law.tree, [len(r.b) for r in law.regions])
    info = {"regions": len(law.regions), "bytes": law.storage_bytes(),
            "bytes_per_region": law.storage_bytes() / max(1, len(law.regions)),
            "parameters": law.parameters, "build_time_s": law.build_time_s,
            "sample_period": law.sample_period, "budget": law.budget,
            "horizons": sorted({r.horizon for r in law.regions}),
            "tree_nodes": cost["nodes"], "tree_depth": cost["depth"],
            "tree_largest_leaf": cost["largest_leaf"],
            "worst_case_dot_products": cost["worst_dot_products"],
            "median_leaf_dot_products": cost["median_dot_products"],
            # the located region's exact base rows, checked once after the walk
            "worst_case_base_rows": int(max((0 if r.base_rows is None else len(r.base_rows)
                                             for r in law.regions), default=0))}
    if args.json:
        _print_json(info)
    else:
        for k, v in info.items():
            print(f"{k:>14}: {v}")
    return 0


# ---------------------------------------------------------------------------- simulate/compare
#: Defaults of the run options of simulate and compare (None in the parser, so that
#: ``--case-of`` can tell that the user gave none of them).
RUN_DEFAULTS = {"duration": 30.0, "target": "square:0,0.4@15", "disturbance": "none", "seed": 0}


def _specs(cfg, args):
    from .simulation import parse_disturbance, parse_target

    for k, v in RUN_DEFAULTS.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    T = cfg.outer.period
    if not (T <= args.duration <= MAX_DURATION):
        raise UsageError(f"--duration = {args.duration!r}: must lie in [{T:g}, {MAX_DURATION:g}] "
                         f"s (one outer period to an hour; a run keeps about 0.6 MB per "
                         "simulated second)")
    if args.seed < 0:
        raise UsageError(f"--seed = {args.seed}: must be >= 0")
    try:
        target = parse_target(args.target)
        dist = parse_disturbance(args.disturbance, cfg.disturbance_bound, seed=args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        dist.check_sample_rate(cfg.inner.sample_rate)
    except ValueError as exc:
        raise UsageError(f"--disturbance = {args.disturbance!r}: {exc}") from None
    lo, hi = cfg.constraints.reference.bounds("base_position")
    for p in getattr(target, "positions", ()):
        if not lo <= p <= hi:
            raise UsageError(f"--target = {args.target!r}: position {p!r} must lie in the X' "
                             f"base-position range [{lo:g}, {hi:g}] m")
    return target, dist


#: Columns of ``simulate --out``'s time series, after ``t``.
TIMESERIES_KEYS = ("u", "u_applied", "u_r", "target", "tip_position", "tip_deflection",
                   "tip_deflection_rate", "base_position", "base_velocity", "V", "status")


def _column_text(values) -> list[str]:
    """``repr(float(v))`` of each value, by column: a column with few distinct values (the
    target, the status, a plan's u_r) formats each distinct bit pattern once (so -0.0 stays
    ``-0.0``)."""
    a = np.ascontiguousarray(values, dtype=np.float64)
    if len(a) > 64:
        bits, inverse = np.unique(a.view(np.int64), return_inverse=True)
        if 4 * len(bits) <= len(a):
            text = list(map(float.__repr__, bits.view(np.float64).tolist()))
            return list(map(text.__getitem__, inverse.tolist()))
    return list(map(float.__repr__, a.tolist()))


def timeseries_csv_rows(t, log, chunk: int = 20_000):
    """The lines of ``simulate --out``'s CSV, in pieces of ``chunk`` rows: the bytes that
    :class:`csv.writer` (its ``\r\n`` line ends, no quoting: float reprs hold no delimiter)
    writes for the header and for the rows ``[repr(float(v)) for v in row]``, formatted column
    by column."""
    yield ",".join(("t",) + TIMESERIES_KEYS) + "\r\n"
    cols = [t] + [log[k] for k in TIMESERIES_KEYS]
    n = len(t)
    for start in range(0, n, chunk):
        text = [_column_text(c[start:start + chunk]) for c in cols]
        yield "\r\n".join(map(",".join, zip(*text))) + "\r\n"


def _write_timeseries(result, path: Path, mat: bool) -> None:
    keys = list(TIMESERIES_KEYS)
    from .files import atomic_write

    with atomic_write(path.with_suffix(".csv"), "w", newline="") as f:
        for piece in timeseries_csv_rows(result.t, result.log):
            f.write(piece)
    if mat:
        from scipy.io import savemat

        with atomic_write(path.with_suffix(".mat"), "wb") as fh:
            savemat(fh, {"t": result.t, **{k: result.log[k] for k in keys}})


def _summary(m: dict) -> dict:
    return {k: v for k, v in m.items() if k != "moves"}


def _law(cfg, path):
    """``--law``: the explicit law, checked completely and against this config's design
    (a UsageError names what differs)."""
    if path is None:
        return None
    from .outer.setup import load_law

    try:
        return load_law(cfg, path)
    except ValueError as exc:
        raise UsageError(f"--law: {exc}") from None


def _controllers(text: str, option: str) -> list[str]:
    """Controller names from ``--controller``/``--controllers``; a UsageError names the bad one."""
    from .simulation.run import CONTROLLER_NAMES

    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names or any(c not in CONTROLLER_NAMES for c in names):
        raise UsageError(f"{option} = {text!r}: each must be one of {', '.join(CONTROLLER_NAMES)}")
    if len(set(names)) != len(names):
        raise UsageError(f"{option} = {text!r}: a controller is repeated")
    return names


def cmd_simulate(args) -> int:
    from .analysis.metrics import run_metrics
    from .simulation.run import simulate

    if args.excitation is not None or args.log is not None:
        if args.controller is not None or args.excitation is None:
            raise UsageError("give either --controller or --excitation EXCITE.csv with --log")
        return cmd_simulate_excitation(args)
    if args.controller is None:
        raise UsageError("simulate needs --controller (or --excitation EXCITE.csv --log LOG)")
    cfg = load_config(args.config)
    if len(_controllers(args.controller, "--controller")) != 1:
        raise UsageError(f"--controller = {args.controller!r}: give one controller")
    out = None
    if args.out:
        from .files import check_writable_folder

        try:
            out = check_writable_folder(args.out, "--out")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.case_of:
        given = [f"--{k}" for k in RUN_DEFAULTS if getattr(args, k) is not None]
        if args.law is not None:
            given.append("--law (the campaign's law is used)")
        if given:
            raise UsageError(f"--case-of replays the case's own move, disturbance and seed: "
                             f"do not give {', '.join(given)}")
        r, what = _replay(args)
        args.duration, args.target, args.disturbance = r.t[-1] + r.t[1], what[0], what[1]
    else:
        target, dist = _specs(cfg, args)
        law = _law(cfg, args.law)
        try:
            r = simulate(cfg, args.controller, duration=args.duration, target=target,
                         disturbance=dist, seed=args.seed, law=law,
                         law_fallback=args.law_fallback)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    m = run_metrics(r, cfg)
    if out is not None:
        from .files import atomic_write

        _write_timeseries(r, out / f"{args.controller}_timeseries", args.mat)
        with atomic_write(out / f"{args.controller}_metrics.json") as fh:
            fh.write(json.dumps(m, indent=1))
    if args.json:
        _print_json(_summary(m))
        return 0
    from .analysis.report import table_text

    print(f"flexbeam simulate: {args.controller} on {args.config}, {args.duration:g} s, "
          f"target {args.target}, disturbance {args.disturbance} (wall {r.wall_time_s:.2f} s)")
    print(table_text({args.controller: m}, {}))
    lat = getattr(r, "replan_latency_s", None)
    if lat is not None and len(lat):
        from .solver_builds import daqp_build

        ms = 1e3 * np.asarray(lat)
        prep = getattr(r, "prepare_time_s", 0.0) or 0.0
        print(f"replanner: {len(ms)} outer periods after the first (u_r = 0), wall time a "
              f"period: median {np.median(ms):.3g} ms, max {ms.max():.3g} ms, "
              f"{int((ms > 5).sum())} over 5 ms"
              + (f"; {1e3 * prep:.3g} ms of plans prepared before the run" if prep else "")
              + f" (this machine, this run; {daqp_build()})")
    if "peak_V_over_c2" in m:
        if cfg.inner.switching == "none":
            # a linear law claims no invariant set (N31): its certificate is the moves' (N36)
            print(f"peak V/c2 = {m['peak_V_over_c2']:.4g} (for the record: a linear law "
                  "(switching = none) claims no Omega; its certificate bounds the outputs "
                  "in X and |u|, see `flexbeam design`)")
        else:
            print(f"peak V/c2 = {m['peak_V_over_c2']:.4g} (Omega: V <= c2)")
    if "explicit_law" in m:
        _print_law_summary(m["explicit_law"])
    return 0


def _print_law_summary(e: dict) -> None:
    """``simulate --law``: what served the periods (the law, rest, each fallback)."""
    why = ", ".join(f"{v} {k}" for k, v in e["fallback_reasons"].items()) or "none"
    if e.get("fallback") == "controller":
        then = (f"to the C controller's fallbacks: tail {e['served_by_tail']}, brake "
                f"{e['braked']}, hold {e['held']}")
    else:
        then = "to the online planner"
    print(f"explicit law: served {e['served']} of {e['periods']} periods, {e['at_rest']} at "
          f"rest, {e['fell_back']} fell back {then} ({why})")


def _replay(args):
    """``simulate --case-of DIR ID``: the case of a campaign, from its seed."""
    from .campaign.replay import replay_case

    folder, case_text = args.case_of
    try:
        case_id = int(case_text)
    except ValueError:
        raise UsageError(f"--case-of ID = {case_text!r}: must be an integer") from None
    try:
        rep = replay_case(folder, case_id, args.config, args.controller, law_path=args.law)
    except ValueError as exc:
        text = str(exc)
        raise UsageError(text if text.startswith(("--case-of", "CONFIG", "--law"))
                         else f"--case-of {folder}: {text}") from None
    return rep.result, (rep.move, rep.disturbance)


def cmd_campaign(args) -> int:
    from .campaign import load_spec, run_campaign, summarise, write_report, write_table

    cfg = load_config(args.config)
    text = Path(args.config).read_text()
    controllers = _controllers(args.controllers, "--controllers")
    spec = load_spec(args.spec)
    from .campaign.spec import check_spec_against_config

    try:
        check_spec_against_config(spec, cfg)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from .campaign.execute import check_campaign_size
    from .campaign.store import prepare_out, write_run

    if args.seed < 0:
        raise UsageError(f"--seed = {args.seed}: must be >= 0")
    if args.scheduler is not None and not re.fullmatch(r"(tcp|tls)://[^\s/:]+:\d{1,5}",
                                                         args.scheduler):
        raise UsageError(f"--scheduler = {args.scheduler!r}: must be tcp://HOST:PORT")
    if args.scheduler is not None:
        from .campaign.execute import require_distributed

        try:
            require_distributed()
        except ImportError as exc:
            raise UsageError(str(exc)) from None
    cpus = os.cpu_count() or 1
    if args.workers is not None and args.workers > 4 * cpus:
        raise UsageError(f"--workers = {args.workers}: more than 4 x the {cpus} CPUs of this "
                         "machine")
    try:
        check_campaign_size(args.cases, controllers)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    law_bytes = None
    if args.law is not None:
        _law(cfg, args.law)
        law_bytes = Path(args.law).read_bytes()
    try:
        out = prepare_out(args.out, force=args.force)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        run = run_campaign(text, str(args.config), spec, cases=args.cases, seed=args.seed,
                           controllers=controllers, scheduler=args.scheduler,
                           workers=args.workers, batch_size=args.batch_size,
                           progress=not args.json and sys.stderr.isatty() or args.progress,
                           law_bytes=law_bytes)
    except ConnectionError as exc:
        raise UsageError(str(exc)) from None
    if not run.rows:
        print(f"flexbeam campaign: {run.partial or 'stopped'} before any case finished; "
              f"nothing written to {out}", file=sys.stderr)
        return 130 if run.partial == "interrupted" else 1
    manifest = {"cases": args.cases, "seed": args.seed, "controllers": controllers,
                "spec": spec.as_dict(), "config": str(args.config), "config_text": text,
                "partial": run.partial, "cases_done": run.cases_done, "law": args.law}
    extra = {"seed": args.seed, "where": run.where, "workers": run.workers,
             "wall_time_s": run.wall_time_s, "batch_size": run.batch_size,
             "partial": run.partial, "cases_done": run.cases_done, "memory": run.memory}
    written = {}

    def files(folder):
        written["table"] = write_table(run.rows, folder / "results.csv")
        written["summary"] = summarise(run.rows, controllers,
                                       cases_per_second=run.cases_per_second,
                                       results=written["table"], extra=extra)
        write_report(run.rows, written["summary"], controllers, folder,
                     rate_bound=max(abs(b) for b in
                                    cfg.constraints.state.bounds("tip_deflection_rate")))

    meta = write_run(out, manifest, files)
    summary, table = dict(written["summary"], run_id=meta["run_id"]), written["table"]
    if run.partial:
        print(f"flexbeam campaign: {run.partial}: {run.cases_done} of {args.cases} cases "
              f"finished; a partial run (marked partial in {out / 'campaign.json'}) was "
              "written", file=sys.stderr)
        if args.json:
            _print_json(summary)
        return 130 if run.partial == "interrupted" else 1
    if args.json:
        _print_json(summary)
        return 0
    print(f"flexbeam campaign: {args.cases} cases x {', '.join(controllers)} on {args.config} "
          f"({run.where}, {run.workers} workers, {run.cases_per_second:.1f} cases/s)")
    print(f"{'controller':>10} {'held':>6} {'viol|held':>10} {'viol|not':>10} "
          f"{'settle p50':>11} {'p99':>8}")
    for c in controllers:
        st = summary["controllers"][c]
        p = st["settling_time"]
        print(f"{c:>10} {st['assumptions_held']:>6} {st['cases_with_violations_when_held']:>10} "
              f"{st['cases_with_violations_when_not_held']:>10} {p.get('p50', float('nan')):>11.3f} "
              f"{p.get('p99', float('nan')):>8.3f}")
    st = summary["controllers"].get("c1", {})
    if "explicit_served" in st:
        print(f"explicit law (C1): served {st['explicit_served']} periods, "
              f"{st['explicit_fell_back']} fell back (to the C controller's plan tail, brake "
              "or hold)")
    from .campaign.summary import memory_line

    print(memory_line(summary["memory"]))
    print(f"table: {table}\nreport: {out / 'campaign.html'}")
    return 0


def cmd_compare(args) -> int:
    from .analysis.compare import compare, write_comparison
    from .analysis.figures import figure_process
    from .analysis.report import table_text
    from .files import check_writable_folder
    from .inner.design import design_inner

    cfg = load_config(args.config)
    target, dist = _specs(cfg, args)
    law = _law(cfg, args.law)
    design = design_inner(cfg)
    try:
        out = check_writable_folder(args.out, "--out")
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    fp = figure_process(cfg, out)      # imports matplotlib during the runs (None: drawn here)
    try:
        result = compare(cfg, duration=args.duration, target=target, disturbance=dist,
                         seed=args.seed, law=law, design=design, progress=sys.stderr.isatty(),
                         description=f"target {args.target}; disturbance {args.disturbance}")
        figs = write_comparison(result, cfg, out, figures=fp)
    finally:
        if fp is not None:
            fp.close()                 # an unsent figure process exits without drawing
    if args.json:
        _print_json(result.summary)
    else:
        print(table_text(result.summary, result.labels))
        _print_equal_safety(result)
        print(f"wrote {out}/metrics.json, metrics.csv, report.html and "
              f"{len(figs)} figure files")
    return 0


def _print_equal_safety(result) -> None:
    """``flexbeam compare``: the move times at equal safety (the fastest tunings in X)."""
    from .analysis.report import equal_safety_text

    text = equal_safety_text(result.fastest, result.summary, result.labels)
    if text:
        print(f"\nmove time at equal safety (fastest tunings inside X on the nominal plant):\n"
              f"{text}")


# ------------------------------------------------------------------------------ export
def cmd_export(args) -> int:
    """``flexbeam export``: the controller as a C99 folder (:mod:`flexbeam.export`)."""
    from .export import export_controller
    from .outer.explicit import ExplicitLaw

    cfg = load_config(args.config)
    try:
        law = None if args.law is None else ExplicitLaw.load(args.law)
        result = export_controller(cfg, args.out, law=law, law_source=args.law,
                                   precision=args.float, force=args.force)
    except ValueError as exc:             # ExportError, LawFileError
        raise UsageError(str(exc)) from None
    if args.json:
        _print_json({"folder": str(result.folder), "files": list(result.files),
                     "config_sha256": result.config_sha256, "commit": result.commit,
                     "regions": result.regions, "data_bytes": result.data_bytes,
                     "estimated": result.estimated, "precision": result.precision})
    else:
        print(f"wrote {result.folder}/: {len(result.files)} files, controller data "
              f"{result.data_bytes} bytes, {result.regions} law regions; "
              f"build with: make -C {result.folder}")
    return 0


def _export_parser(sub) -> None:
    e = sub.add_parser("export", help="the controller as a self-contained C99 folder "
                                      "(static data, sources, example, CMake and make)")
    e.add_argument("config", help="TOML configuration")
    e.add_argument("--law", metavar="LAW.npz", help="the explicit law of the outer loop "
                                                    "(flexbeam explicit build)")
    e.add_argument("--float", choices=("double", "float"), default="double",
                   help="the controller's real type (default double)")
    e.add_argument("--out", required=True, metavar="DIR", help="folder to write")
    e.add_argument("--force", action="store_true", help="replace a non-empty DIR")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=cmd_export)



# ------------------------------------------------------------------------ fmu (issue 15)
def cmd_fmu(args) -> int:
    """``flexbeam fmu controller|plant``: FMI 2.0 or 3.0 co-simulation units
    (:mod:`flexbeam.fmu`)."""
    from .fmu import build_controller_fmu, build_plant_fmu
    from .fmu.package import check_output_file

    try:
        check_output_file(args.out)          # before the design's seconds of work
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    cfg = load_config(args.config)
    try:
        if args.unit == "controller":
            from .outer.explicit import ExplicitLaw

            law = None if args.law is None else ExplicitLaw.load(args.law)   # matched later
            result = build_controller_fmu(cfg, args.out, law=law, law_source=args.law,
                                          fmi_version=args.fmi_version)
        else:
            result = build_plant_fmu(cfg, args.out, fmi_version=args.fmi_version)
    except ValueError as exc:             # FMUError, ExportError, LawFileError
        raise UsageError(str(exc)) from None
    if args.json:
        _print_json({"path": str(result.path), "guid": result.guid,
                     "model_identifier": result.identifier, "files": list(result.files),
                     "step_size": result.step_size, "config_sha256": result.config_sha256,
                     "regions": result.regions, "fmi_version": args.fmi_version})
    else:
        print(f"wrote {result.path}: FMI {args.fmi_version}.0 co-simulation, "
              f"{result.identifier}, step {result.step_size:g} s, {len(result.files)} files "
              "(linux x86-64 binary and sources)"
              + (f", {result.regions} law regions" if args.unit == "controller" else ""))
    return 0


def _fmu_parser(sub) -> None:
    f = sub.add_parser("fmu", help="FMI 2.0 (or 3.0) co-simulation units of the controller "
                                   "and of the rig's truth plant")
    units = f.add_subparsers(dest="unit", required=True)
    c = units.add_parser("controller", help="the certified controller (the exported C "
                                            "controller) at the inner rate")
    c.add_argument("config", help="TOML configuration")
    c.add_argument("--law", metavar="LAW.npz",
                   help="the explicit law of the outer loop (flexbeam explicit build); required")
    p = units.add_parser("plant", help="the truth plant: modes, friction, sensors, a "
                                       "disturbance input")
    p.add_argument("config", help="TOML configuration")
    for q, default in ((c, "flexbeam_controller.fmu"), (p, "flexbeam_rig.fmu")):
        q.add_argument("--out", required=True, metavar="X.fmu", help=f"file to write (e.g. "
                                                                     f"{default})")
        q.add_argument("--json", action="store_true", help="print one JSON object")
        q.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                       help="FMI 2.0 (default) or 3.0 co-simulation")
        q.set_defaults(func=cmd_fmu)


# ----------------------------------------------------------------- identification (issue 18)
def _band(text: str | None):
    if text is None:
        return None
    try:
        f1, f2 = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--band = {text!r}: must be F1,F2 (Hz)") from None
    return (f1, f2)


def cmd_excite(args) -> int:
    from .identify.excitation import ExcitationError, excitation, write_excitation

    cfg = load_config(args.config)
    try:
        exc = excitation(cfg, args.signal, band=_band(args.band), amplitude=args.amplitude,
                         duration=args.duration, periods=args.periods, seed=args.seed)
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_excitation(exc, args.out)
    except ExcitationError as exc_:
        raise UsageError(str(exc_)) from None
    except OSError as err:
        raise UsageError(f"--out = {args.out!r}: cannot be written ({err.strerror})") from None
    out = {"path": str(args.out), "signal": exc.signal, "band": list(exc.band),
           "amplitude": exc.amplitude, "duration": exc.duration,
           "period": exc.period_samples / exc.sample_rate, "periods": exc.periods,
           "peaks": {k: [v[0], v[1]] for k, v in exc.peaks.items()}}
    if args.json:
        _print_json(out)
        return 0
    print(f"flexbeam excite: {exc.signal} {exc.band[0]:g}-{exc.band[1]:g} Hz, peak "
          f"{exc.amplitude:.4g} V, {exc.duration:g} s ({exc.periods} averaged periods of "
          f"{out['period']:g} s) -> {args.out}")
    for k, (pk, lim) in exc.peaks.items():
        if k == "base_position":
            print(f"  model worst case {k}: [{pk[0]:.4g}, {pk[1]:.4g}] (X: [{lim[0]:g}, "
                  f"{lim[1]:g}])")
        else:
            print(f"  model worst case |{k}|: {pk:.4g} (limit {lim:g})")
    return 0


def cmd_simulate_excitation(args) -> int:
    """``simulate CONFIG --excitation EXCITE.csv --log LOG.csv``: the truth plays it."""
    from .identify.excitation import ExcitationError, read_excitation
    from .identify.experiment import run_excitation
    from .identify.log import write_log

    cfg = load_config(args.config)
    if args.log is None:
        raise UsageError("--excitation needs --log LOG.csv (where the log is written)")
    try:
        exc = read_excitation(args.excitation)
        log = run_excitation(cfg, exc, seed=args.seed or 0)
        Path(args.log).parent.mkdir(parents=True, exist_ok=True)
        write_log(log, args.log)
    except (ExcitationError, ValueError) as err:
        raise UsageError(str(err)) from None
    except OSError as err:
        raise UsageError(f"--log = {args.log!r}: cannot be written ({err.strerror})") from None
    if args.json:
        _print_json({"path": str(args.log), "samples": log.n,
                     "peak_tip_deflection": float(np.max(np.abs(log.tip_deflection))),
                     "peak_input": float(np.max(np.abs(log.u)))})
        return 0
    print(f"flexbeam simulate: {args.excitation} on the truth of {args.config} -> {args.log} "
          f"({log.n} samples, peak |u| {np.max(np.abs(log.u)):.3g} V, peak |w| "
          f"{np.max(np.abs(log.tip_deflection)):.3g} m)")
    return 0


def cmd_identify(args) -> int:
    from .identify.log import LogError, read_log
    from .identify.result import identify

    prior = load_config(args.config) if args.config else None
    if args.out and prior is None:
        raise UsageError("--out needs --config CONFIG (the rig's geometry, X and controller "
                         "settings, which a log does not hold)")
    if args.report:
        from .files import check_writable_folder

        try:
            check_writable_folder(args.report, "--report")
        except ValueError as err:
            raise UsageError(str(err)) from None
    try:
        log = read_log(args.log)
        ident = identify(log, args.modes, prior)
    except (LogError, ValueError) as err:
        raise UsageError(str(err)) from None
    written = []
    if args.out:
        from .identify.export import write_identified

        try:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            written = [str(p) for p in write_identified(ident, args.config, args.out)]
        except OSError as err:
            raise UsageError(f"--out = {args.out!r}: cannot be written ({err.strerror})") \
                from None
    if args.report:
        from .identify.report import write_report

        write_report(ident, args.report)
    if args.json:
        out = ident.as_json()
        out["path"] = written[0] if written else None
        out["campaign_path"] = written[1] if written else None
        _print_json(out)
        return 0
    print(f"flexbeam identify: {args.log}, {args.modes} modes, {ident.interval_text}")
    for i, (w, z, r) in enumerate(zip(ident.omega, ident.zeta, ident.participation)):
        print(f"  mode {i + 1}: omega {w.value:.5g} [{w.low:.5g}, {w.high:.5g}] rad/s, zeta "
              f"{z.value:.3g} [{z.low:.3g}, {z.high:.3g}], participation {r.value:.4g}")
    for name in ("k_over_mass", "b_over_mass", "coulomb_over_mass"):
        e = getattr(ident, name)
        print(f"  {name}: {e.value:.6g} [{e.low:.6g}, {e.high:.6g}]")
    print(f"  modal fit: chi2/nu = {ident.modal.chi2_reduced:.3g} on {ident.modal.lines} lines")
    for p in written:
        print(f"  wrote {p}")
    return 0


def _add_identify_parsers(sub) -> None:
    from .identify.excitation import SIGNALS

    e = sub.add_parser("excite", help="an excitation for identifying the rig, checked on the "
                                      "model under C3's stiff base PD")
    e.add_argument("config", help="TOML configuration (the prior model of the rig)")
    e.add_argument("--signal", required=True, choices=SIGNALS)
    e.add_argument("--band", metavar="F1,F2", help="Hz (default: half the first mode to 1.3 x "
                                                   "the last)")
    e.add_argument("--amplitude", type=float, help="peak of the broadband voltage (V; "
                                                   "default half of what the model allows)")
    e.add_argument("--duration", type=float, help="seconds (default: 8 averaged periods)")
    e.add_argument("--periods", type=_positive_int("--periods"), default=8,
                   help="averaged periods when --duration is not given")
    e.add_argument("--seed", type=int, default=0, help="PRBS start state")
    e.add_argument("--out", required=True, metavar="EXCITE.csv")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_excite)
    i = sub.add_parser("identify", help="stage and beam modes from a rig log, with intervals; "
                                        "writes an identified config")
    i.add_argument("log", help="log written by the rig or 'flexbeam simulate --excitation'")
    i.add_argument("--config", help="prior config (geometry, X, controller); needed by --out")
    i.add_argument("--modes", type=_positive_int("--modes"), default=3)
    i.add_argument("--out", metavar="identified.toml",
                   help="write the identified config and, beside it, STEM-campaign.toml")
    i.add_argument("--report", metavar="DIR", help="Bode plots, residuals and a page")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_identify)

# -------------------------------------------------------------------------------------- main
def _model_parser(sub) -> None:
    """``model``."""
    m = sub.add_parser("model", help="modal model of the beam and the state space (8)-(10)")
    m.add_argument("config", help="TOML configuration")
    m.add_argument("--modes", type=_positive_int("--modes"), help="number of modes (default [model] modes)")
    m.add_argument("--json", action="store_true", help="print one JSON object")
    m.add_argument("--plot", metavar="FILE.png", help="draw the mode shapes to FILE")
    m.set_defaults(func=cmd_model)


def _design_parser(sub) -> None:
    """``design``."""
    d = sub.add_parser("design", help="inner-loop design (section V) and its certificate")
    d.add_argument("config", help="TOML configuration")
    d.add_argument("--json", action="store_true", help="print one JSON object")
    d.add_argument("--counterexample", metavar="FILE.csv",
                   help="write the worst disturbance of the l1 certificate's nominal vertex, "
                        "for 'flexbeam simulate --disturbance file:FILE.csv --target 0'")
    d.add_argument("--combinations", action="store_true",
                   help="check both certificates at all 3^modes combinations of the per-mode "
                        "frequency (low, nominal, high) instead of nominal, all-low, all-high "
                        "(l1) and nominal plus the 2^modes corners (moves)")
    d.add_argument("--exact-moves", action="store_true",
                   help="the move certificate over every move length, from the plan's "
                        "critical regions (minutes for an LQG law, about 35 min with a Youla "
                        "filter), instead of a grid of lengths")
    d.add_argument("--move-counterexample", metavar="FILE.csv",
                   help="write the worst disturbance for w' on the worst move of the move "
                        "certificate (nominal truth), with the replay command")
    d.add_argument("--limits", action="store_true",
                   help="the smallest worst-case peak of w' that any linear law on the "
                        "measured w, p_b can guarantee against d and the quantum (a linear "
                        "programme, about 15 s), beside this law's")
    d.add_argument("--limit-horizon", type=_positive_int("--limit-horizon"), default=200,
                   metavar="H", help="samples of the impulse responses in --limits "
                                     "(default 200)")
    d.add_argument("--youla", metavar="OUT.toml",
                   help="design a Youla filter on the Kalman filter's innovation that "
                        "minimises the largest check of the move certificate (a sequential "
                        "LP, 15 s to minutes per iteration), write the config with it to "
                        "OUT.toml (after every accepted step too, so that a stopped design "
                        "keeps its best iterate), and report the certificate of that config")
    d.add_argument("--youla-iterations", type=_positive_int("--youla-iterations"), default=30,
                   metavar="N", help="iterations of --youla (default 30)")
    d.add_argument("--youla-reference", action="store_true",
                   help="with --youla: design the feedforward gains too (the basis driven by "
                        "u_r, youla_gains_reference), from 0 if the config has none")
    d.add_argument("--youla-settling", type=float, nargs=2, metavar=("AFTER", "BAND"),
                   help="with --youla: also keep the tip-position error of each move from "
                        "AFTER (s) after its plan's end within the larger of BAND (m) and "
                        "what the starting law leaves (a feedforward can otherwise lag the "
                        "reference to lower its peaks); with --youla-reference the default "
                        "is 0.04 5e-5")
    d.set_defaults(func=cmd_design)


def _plan_parser(sub) -> None:
    """``plan``."""
    pl = sub.add_parser("plan", help="time-optimal reference (28) from a state to a target")
    pl.add_argument("config", help="TOML configuration")
    pl.add_argument("--target", type=float, required=True, help="tip target p_ed (m)")
    pl.add_argument("--from", dest="from_state", metavar="STATE",
                    help="start state q1,q1',...,p_b,p_b' (default: at rest at 0)")
    pl.add_argument("--sample-period", type=float, help="planning grid Ts (s), e.g. 0.005")
    pl.add_argument("--json", action="store_true", help="print one JSON object")
    pl.add_argument("--plot", metavar="FILE.png", help="plot the plan")
    pl.set_defaults(func=cmd_plan)


def _explicit_parser(sub) -> None:
    """``explicit build|check|info``."""
    ex = sub.add_parser("explicit", help="the explicit piecewise-affine law (29)")
    exs = ex.add_subparsers(dest="explicit_command", required=True)
    b = exs.add_parser("build", help="compute the law offline (multi-parametric QP)")
    b.add_argument("config", help="TOML configuration")
    b.add_argument("--out", required=True, metavar="LAW", help="output file (.npz)")
    b.add_argument("--samples", type=int, default=2000,
                   help="uniform parameter samples (the sampled builder)")
    b.add_argument("--moves", type=int, default=40, help="rest-to-rest moves sampled")
    b.add_argument("--moves-between", metavar="P1,P2,...",
                   help="also sample the rest-to-rest moves between these positions")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--progress", action="store_true", help="progress bar even when piped")
    b.add_argument("--complete", action="store_true",
                   help="the complete partition by facet exploration (issue 13) instead of "
                        "sampling")
    b.add_argument("--max-regions", type=int, help="--complete: stop after this many regions "
                                                    "(default 200000)")
    b.add_argument("--time-limit", type=float, metavar="S",
                   help="--complete: stop after S seconds")
    b.add_argument("--box-scale", type=float, default=1.0, metavar="F",
                   help="--complete: the parameter box of X' scaled by F around the rest "
                        "state (the declared box; default 1)")
    b.add_argument("--survey", type=int, default=500, metavar="N",
                   help="--complete: classify N seeded points of the box (feasible, located, "
                        "why infeasible); 0: none")
    b.add_argument("--workers", type=_positive_int("--workers"),
                   help="--complete: local processes for the exploration (default 1; the "
                        "partition does not depend on it)")
    b.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="--complete: run the exploration's tasks on this Dask scheduler")
    b.add_argument("--checkpoint", metavar="FILE",
                   help="--complete: write the exploration's state to FILE (every minute and "
                        "at the end) and continue from FILE when it exists")
    b.add_argument("--no-reflect", action="store_true",
                   help="--complete: explore both halves of the box instead of reflecting "
                        "the regions found through theta -> -theta (same regions; slower)")
    b.set_defaults(func=cmd_explicit_build)
    ch = exs.add_parser("check", help="compare a law with the online planner on seeded "
                        "parameters in its box")
    ch.add_argument("law", help="file written by 'explicit build'")
    ch.add_argument("--samples", type=_positive_int("--samples"), default=1000)
    ch.add_argument("--seed", type=int, default=0)
    ch.add_argument("--config", help="check against this config (default: the one the law "
                                     "was built from, stored in the law)")
    ch.add_argument("--workers", type=_positive_int("--workers"),
                    help="local processes (default 1)")
    ch.add_argument("--progress", action="store_true", help="progress bar even when piped")
    ch.add_argument("--json", action="store_true")
    ch.set_defaults(func=cmd_explicit_check)
    i = exs.add_parser("info", help="size of a stored law")
    i.add_argument("law", help="file written by 'explicit build'")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_explicit_info)


def _run_parser(sub, cmd: str) -> None:
    """``simulate`` or ``compare`` (the options they share, defined once)."""
    hlp = {"simulate": "closed-loop run of one controller on the truth plant",
           "compare": "all controllers: metrics table, figures 5-7 and 10, report"}[cmd]
    sp = sub.add_parser(cmd, help=hlp)
    sp.add_argument("config", help="TOML configuration")
    if cmd == "simulate":
        sp.add_argument("--controller",
                        help="c1, c2, c3, c4, zv, zvd or ruckig (or --excitation)")
        sp.add_argument("--excitation", metavar="EXCITE.csv",
                        help="play an excitation (flexbeam excite) on the truth plant "
                             "under its stabiliser instead of a controller; needs --log")
        sp.add_argument("--log", metavar="LOG.csv", help="rig log written by --excitation")
        sp.add_argument("--mat", action="store_true", help="also write a .mat file")
        sp.add_argument("--out", help="folder for the time series and metrics")
        sp.add_argument("--case-of", nargs=2, metavar=("DIR", "ID"),
                        help="replay case ID of the campaign in DIR (its seed, truth, "
                             "disturbance and move)")
    else:
        sp.add_argument("--out", required=True, help="folder for the report")
    sp.add_argument("--duration", type=float, default=None, help="seconds (default 30)")
    sp.add_argument("--target", default=None,
                    help="square:P0,P1@H | step:P | P (default the paper's square wave)")
    sp.add_argument("--disturbance", default=None,
                    help="none | constant:A | step:A@T | sine:A@F | square:A@F | random:A | "
                         "adversarial[:A]")
    sp.add_argument("--seed", type=int, default=None)
    sp.add_argument("--law", metavar="LAW.npz",
                    help="run C1's outer loop from this explicit law (flexbeam explicit "
                         "build), as the exported C controller does")
    if cmd == "simulate":
        sp.add_argument("--law-fallback", choices=("controller", "planner"),
                        default="controller",
                        help="with --law, outside the law's partition: the C controller's "
                             "fallbacks (plan tail, brake, hold; its outer step itself, "
                             "default) or the online planner")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(func=cmd_simulate if cmd == "simulate" else cmd_compare)


def _campaign_parser(sub) -> None:
    """``campaign``."""
    c = sub.add_parser("campaign", help="robustness campaign: seeded Monte Carlo cases, "
                                        "locally or on a Dask cluster")
    c.add_argument("config", help="TOML configuration")
    c.add_argument("--cases", type=_positive_int("--cases"), required=True)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--spec", metavar="FILE.toml", help="[campaign] table: what varies, ranges")
    c.add_argument("--controllers", default="c1", help="comma-separated (default c1)")
    c.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a Dask scheduler")
    c.add_argument("--workers", type=_positive_int("--workers"),
                   help="local processes (default: all CPUs)")
    c.add_argument("--batch-size", type=_positive_int("--batch-size"),
                   help="cases per task (default: about 0.5 s of work)")
    c.add_argument("--out", default="results/campaign", help="folder (default results/campaign)")
    c.add_argument("--law", metavar="LAW.npz",
                   help="run C1's outer loop from this explicit law in every case")
    c.add_argument("--force", action="store_true",
                   help="replace a run already in --out (default: refuse)")
    c.add_argument("--progress", action="store_true", help="progress bar even when piped")
    c.add_argument("--json", action="store_true", help="print the summary object")
    c.set_defaults(func=cmd_campaign)


#: The sub-commands, in the order of ``flexbeam --help``, each with the function that adds
#: its parser (``excite`` and ``identify`` share one).
_SUBCOMMANDS = (("model", _model_parser), ("design", _design_parser), ("plan", _plan_parser),
                ("explicit", _explicit_parser),
                ("simulate", lambda sub: _run_parser(sub, "simulate")),
                ("compare", lambda sub: _run_parser(sub, "compare")),
                ("campaign", _campaign_parser), ("export", _export_parser),
                ("fmu", _fmu_parser), ("excite", _add_identify_parsers),
                ("identify", _add_identify_parsers))

#: The sub-command names.
COMMANDS = tuple(name for name, _ in _SUBCOMMANDS)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``flexbeam`` argument parser.

    Parameters
    ----------
    command : str, optional
        One of :data:`COMMANDS`: only that sub-command's parser is built under the top
        level (and ``identify``'s with ``excite``'s, which share a builder), which is what
        :func:`main` parses a command line with. That sub-command's arguments, defaults,
        help and errors are those of the whole parser: the top level's usage line names
        every sub-command either way. Building all 16 parsers took 15-35 ms of a 0.45 s
        ``flexbeam simulate`` (docs/paper-notes.md N39, session 13). Default: all of them
        (``flexbeam --help``, an unknown or missing sub-command).
    """
    if command is not None and command not in COMMANDS:
        raise ValueError(f"command = {command!r}: must be one of {', '.join(COMMANDS)}")
    p = argparse.ArgumentParser(prog="flexbeam", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True,
                           metavar=None if command is None else "{%s}" % ",".join(COMMANDS))
    done = set()
    for name, add in _SUBCOMMANDS:
        if (command is None or name == command) and add not in done:
            add(sub)
            done.add(add)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``flexbeam`` console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else None)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, UsageError, DesignError) as exc:
        print(f"flexbeam: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexbeam: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # pragma: no cover
        return 0


def run() -> None:
    """The console script: :func:`main`, then exit with its code. Once the work is done and
    its files are written, a late Ctrl-C no longer interrupts the interpreter's shutdown
    (which joins the worker pools) into a second failure."""
    import signal

    code = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(code)


if __name__ == "__main__":
    run()
