"""Campaign results: the table (CSV), the summary (JSON), histograms and scatter plots, an HTML page."""

from __future__ import annotations

import csv
import heapq
import html
import json
from pathlib import Path

import numpy as np

__all__ = ["summarise", "degradation", "write_table", "read_table", "write_report", "WORST_CASES",
           "LEVEL_BINS", "memory_line"]

#: Worst cases listed in the summary, per controller.
WORST_CASES = 5


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)                 # round-trips exactly
    return str(v)


def write_table(rows: list[dict], path: Path) -> Path:
    """One row per case and controller, floats written to round-trip exactly."""
    from ..files import atomic_write

    if not rows:
        raise ValueError(f"{path}: no rows to write")
    keys = list(rows[0])
    with atomic_write(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for r in rows:
            w.writerow([_fmt(r[k]) for k in keys])
    return path


def read_table(path: Path) -> list[dict]:
    """The rows of :func:`write_table` back, with numbers and booleans parsed."""
    def parse(v: str):
        if v == "":
            return None
        if v in ("true", "false"):
            return v == "true"
        try:
            return int(v)
        except ValueError:
            pass
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in r.items()} for r in csv.DictReader(f)]


#: Disturbance-level bins (multiples of d) of :func:`degradation`.
LEVEL_BINS = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.25), (1.25, np.inf))


def _reason(r: dict) -> str:
    if r["assumptions_held"]:
        return "held"
    broken = [name for key, name in (("disturbance_within_bound", "disturbance above d"),
                                     ("model_matches", "model differs"),
                                     ("spillover_stable", "spillover unstable"))
              if not r[key]]
    return " + ".join(broken)


def _group(rows: list[dict]) -> dict:
    viol = [r for r in rows if r["violations"] > 0]
    rate = np.array([r["peak_tip_deflection_rate"] for r in rows])
    return {"cases": len(rows), "with_violations": len(viol),
            "violation_rate": len(viol) / len(rows),
            "peak_tip_deflection_rate_p50": float(np.median(rate)),
            "peak_tip_deflection_rate_p90": float(np.percentile(rate, 90)),
            "peak_tip_deflection_p90": float(np.percentile(
                [r["peak_tip_deflection"] for r in rows], 90))}


def degradation(rows: list[dict]) -> dict:
    r"""How far the cases degrade, grouped two ways: by which assumptions they break
    (``"held"``, ``"disturbance above d"``, ``"model differs"``, combinations) and by the
    disturbance level in multiples of :math:`d` (:data:`LEVEL_BINS`, each ``(lo, hi]``, the first
    with 0). Each group: cases, cases
    with a sample outside X, their rate, and percentiles of the peak :math:`|w'|` and
    :math:`|w|`."""
    by_reason: dict[str, list] = {}
    for r in rows:
        by_reason.setdefault(_reason(r), []).append(r)
    by_level = {}
    for lo, hi in LEVEL_BINS:
        g = [r for r in rows if lo < r["level"] <= hi or (lo == 0.0 and r["level"] == 0.0)]
        if g:
            by_level[f"{lo:g}-{hi:g} d" if np.isfinite(hi) else f"> {lo:g} d"] = _group(g)
    return {"by_assumption": {k: _group(v) for k, v in sorted(by_reason.items())},
            "by_level": by_level}


def _stats(rows: list[dict]) -> dict:
    held = [r for r in rows if r["assumptions_held"]]
    not_held = [r for r in rows if not r["assumptions_held"]]
    settle = np.array([r["settling_time"] for r in rows if r["settling_time"] is not None])
    # sorted(..., reverse=True)[:WORST_CASES], ties in the same order, without a sorted
    # copy of the table and its keys (6 MB at 10^5 rows)
    worst = heapq.nlargest(WORST_CASES, rows,
                           key=lambda r: (r["violations"], r["peak_tip_deflection_rate"]))
    pct = {f"p{q}": float(np.percentile(settle, q)) for q in (50, 90, 99)} if len(settle) else {}
    return {
        "cases": len(rows),
        "assumptions_held": len(held),
        "cases_with_violations_when_held": sum(r["violations"] > 0 for r in held),
        "cases_with_violations_when_not_held": sum(r["violations"] > 0 for r in not_held),
        # held with the sensors within the config's too: inside the move certificate whole
        "held_with_declared_sensors": sum(bool(r.get("sensors_within")) for r in held),
        "cases_with_violations_when_held_with_declared_sensors": sum(
            r["violations"] > 0 for r in held if r.get("sensors_within")),
        "violation_rate_when_held": (sum(r["violations"] > 0 for r in held) / len(held)
                                     if held else None),
        "violation_rate_when_not_held": (sum(r["violations"] > 0 for r in not_held)
                                         / len(not_held) if not_held else None),
        "never_settled": sum(r["settling_time"] is None for r in rows),
        "settling_time": {"max": float(settle.max()) if len(settle) else None, **pct},
        "worst_cases": [{"case_id": r["case_id"], "seed": r["seed"],
                         "violations": r["violations"],
                         "peak_tip_deflection_rate": r["peak_tip_deflection_rate"],
                         "assumptions_held": r["assumptions_held"]} for r in worst],
        "degradation": degradation(rows) if rows else {},
        **_explicit(rows),
    }


def _explicit(rows: list[dict]) -> dict:
    """With an explicit law: the periods it served and those that fell back, summed."""
    served = [r.get("explicit_served") for r in rows if r.get("explicit_served") is not None]
    if not served:
        return {}
    return {"explicit_served": int(sum(served)),
            "explicit_fell_back": int(sum(r["explicit_fell_back"] for r in rows
                                          if r.get("explicit_fell_back") is not None))}


def summarise(rows: list[dict], controllers: list[str], *, cases_per_second: float,
              results: Path, extra: dict | None = None) -> dict:
    """The summary object: the first controller's figures at the top level (the keys of
    ``flexbeam campaign --json``), every controller's under ``controllers``."""
    per = {c: _stats([r for r in rows if r["controller"] == c]) for c in controllers}
    top = dict(per[controllers[0]])
    top.update(cases_per_second=float(cases_per_second), results=str(results),
               controller=controllers[0], controllers=per, **(extra or {}))
    return top


def _html_table(head, body) -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    trs = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row) + "</tr>"
                  for row in body)
    return f"<table><tr>{th}</tr>{trs}</table>"


#: The columns :func:`write_report` plots and their types.
_PLOTTED = {"settling_time": float, "level": float, "peak_tip_deflection_rate": float,
            "assumptions_held": bool, "mismatch_1": float, "peak_tip_deflection": float,
            "violations": int}


def _columns(rows: list[dict]) -> dict:
    """The plotted columns of ``rows`` as arrays: a settling time of None (a case that never
    settled) is NaN, a row without ``mismatch_1`` has 0."""
    def value(r, key):
        v = r.get(key, 0.0) if key == "mismatch_1" else r[key]
        return np.nan if v is None else v

    return {key: np.fromiter((value(r, key) for r in rows), dtype, count=len(rows))
            for key, dtype in _PLOTTED.items()}


def memory_line(mem: dict) -> str:
    """The peak resident memory of a run in one sentence (MiB = 2^20 bytes)."""
    mib = 1 << 20
    line = f"Peak resident memory: parent {mem['parent_peak_rss_bytes'] / mib:.0f} MiB"
    if mem.get("workers_measured"):
        line += (f", largest of {mem['workers_measured']} workers "
                 f"{mem['workers_peak_rss_bytes_max'] / mib:.0f} MiB, sum of the workers "
                 f"{mem['workers_peak_rss_bytes_sum'] / mib:.0f} MiB")
    else:
        line += " (the cases ran in it)"
    how = mem.get("measured_with", "").split(" of each process")[0]
    return line + f" ({how} of each process; shared pages count in each)."


def write_report(rows: list[dict], summary: dict, controllers: list[str], out: Path, *,
                 rate_bound: float = 0.08) -> Path:
    """Histograms, scatter plots (PNG files) and one self-contained ``campaign.html``;
    ``rate_bound`` is the deflection-rate bound of X drawn on the scatter plot (m/s).

    With a ``summary["memory"]`` (:attr:`~flexbeam.campaign.execute.CampaignRun.memory`), its
    ``parent_peak_rss_bytes`` is brought up to the parent's peak after the figures are drawn
    (in ``summary`` itself, before ``summary.json`` is written) and the page says it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..analysis.report import embedded_png, html_page
    from ..files import atomic_write

    captions = {"settling_histogram": "Settling time",
                "rate_vs_level": "Deflection rate against disturbance level",
                "deflection_vs_mismatch": "Deflection against frequency mismatch"}
    imgs = {}

    def save(name, f):
        # each figure written and closed before the next is drawn: a scatter of 10^5 cases
        # holds about 8 MB of matplotlib's arrays (N39, session 15)
        with atomic_write(out / f"{name}.png", "wb") as fh:
            f.savefig(fh, format="png", dpi=110, bbox_inches="tight")
        plt.close(f)
        imgs[name] = embedded_png(out / f"{name}.png", captions[name])

    # each plotted column once per controller, as a numpy array (8 bytes a case)
    cols = {c: _columns([r for r in rows if r["controller"] == c]) for c in controllers}
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for c in controllers:
        s = cols[c]["settling_time"]
        s = s[~np.isnan(s)]
        if len(s):
            ax.hist(s, bins=40, alpha=0.6, label=c)
    ax.set_xlabel("settling time of the tip (s)")
    ax.set_ylabel("cases")
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    else:
        ax.text(0.5, 0.5, "no case settled", transform=ax.transAxes, ha="center")
    save("settling_histogram", fig)

    fig, axes = plt.subplots(1, len(controllers), figsize=(4.2 * len(controllers), 3.4),
                             squeeze=False, sharey=True)
    for ax, c in zip(axes[0], controllers):
        k = cols[c]
        for held, col, lab in ((True, "tab:blue", "assumptions held"),
                               (False, "tab:orange", "not held")):
            m = k["assumptions_held"] == held
            if m.any():
                ax.scatter(k["level"][m], k["peak_tip_deflection_rate"][m], s=6, c=col,
                           label=lab, alpha=0.6)
        ax.axhline(rate_bound, color="k", lw=0.8, ls="--")
        ax.set_title(c)
        ax.set_xlabel("disturbance level / d")
    axes[0][0].set_ylabel("peak |w'| (m/s); bound dashed")
    axes[0][0].legend(fontsize=7)
    save("rate_vs_level", fig)

    fig, axes = plt.subplots(1, len(controllers), figsize=(4.2 * len(controllers), 3.4),
                             squeeze=False, sharey=True)
    from matplotlib.colors import to_rgba

    red, green = np.array(to_rgba("tab:red")), np.array(to_rgba("tab:green"))
    for ax, c in zip(axes[0], controllers):
        k = cols[c]
        col = np.where((k["violations"] > 0)[:, None], red, green)
        ax.scatter(np.abs(k["mismatch_1"]), k["peak_tip_deflection"] * 1e3, s=6, c=col,
                   alpha=0.6)
        ax.set_title(f"{c}: red = samples outside X")
        ax.set_xlabel("|mode-1 frequency mismatch|")
    axes[0][0].set_ylabel("peak |w| (mm)")
    save("deflection_vs_mismatch", fig)
    del cols

    def table():
        head = ("controller", "cases", "assumptions held", "with violations (held)",
                "with violations (not held)", "never settled", "settling p50 (s)",
                "settling p99 (s)")
        body = []
        for c in controllers:
            s = summary["controllers"][c]
            st = s["settling_time"]
            body.append((c, s["cases"], s["assumptions_held"],
                         s["cases_with_violations_when_held"],
                         s["cases_with_violations_when_not_held"], s["never_settled"],
                         f"{st.get('p50', float('nan')):.3f}", f"{st.get('p99', float('nan')):.3f}"))
        return _html_table(head, body)

    def degradation_table():
        head = ("controller", "group", "cases", "with violations", "rate",
                "peak |w'| p50 (m/s)", "peak |w'| p90 (m/s)", "peak |w| p90 (mm)")
        body = []
        for c in controllers:
            deg = summary["controllers"][c].get("degradation", {})
            for part in ("by_assumption", "by_level"):
                for name, g in deg.get(part, {}).items():
                    body.append((c, name, g["cases"], g["with_violations"],
                                 f"{g['violation_rate']:.3f}",
                                 f"{g['peak_tip_deflection_rate_p50']:.4f}",
                                 f"{g['peak_tip_deflection_rate_p90']:.4f}",
                                 f"{1e3 * g['peak_tip_deflection_p90']:.2f}"))
        return _html_table(head, body)

    worst = "".join(
        f"<li>{html.escape(c)}: case {w['case_id']} (seed {w['seed']}), {w['violations']} "
        f"samples outside X, peak |w'| {w['peak_tip_deflection_rate']:.4f} m/s, assumptions "
        f"{'held' if w['assumptions_held'] else 'not held'} &mdash; replay: <code>flexbeam "
        f"simulate CONFIG --case-of {html.escape(str(out))} {w['case_id']} --controller "
        f"{html.escape(c)}</code></li>"
        for c in controllers for w in summary["controllers"][c]["worst_cases"])
    body = f"""<p>{summary['cases']} cases, seed {summary.get('seed')}, {summary['cases_per_second']:.1f}
cases/s ({html.escape(str(summary.get('where')))}, {summary.get('workers')} workers). Assumptions: the
lumped disturbance within d, the truth within the config's declared truth (its truth modes, each
frequency within [beam] frequency_uncertainty, the tip mass within tip_mass_uncertainty), and a
stable linear loop on the case's truth (docs/paper-notes.md N25, N28).</p>
{table()}
<h2>How far it degrades</h2>
<p>By the assumptions a case breaks, then by the disturbance level.</p>
{degradation_table()}
<h2>Worst cases</h2><ul>{worst}</ul>
{''.join(imgs.values())}"""
    mem = summary.get("memory")
    if mem:
        # the parent's peak with the report drawn: the whole run's, but for writing the page
        from .execute import peak_rss_bytes

        mem["parent_peak_rss_bytes"] = max(mem["parent_peak_rss_bytes"], peak_rss_bytes())
        body += f"<p>{memory_line(mem)}</p>"
    page = html_page("flexbeam robustness campaign", body)
    path = out / "campaign.html"
    with atomic_write(path) as fh:
        fh.write(page)
    with atomic_write(out / "summary.json") as fh:
        fh.write(json.dumps(summary, indent=1, allow_nan=False))
    return path
