"""The comparison report: a metrics table (terminal, CSV, JSON) and a self-contained HTML page."""

from __future__ import annotations

import json
from pathlib import Path

# html, csv and base64 are imported where used: `flexbeam simulate` prints a table only

__all__ = ["SUMMARY_KEYS", "table_text", "equal_safety_rows", "equal_safety_text",
           "equal_safety_html", "write_csv", "write_html", "html_page", "embedded_png"]

SUMMARY_KEYS = ("settling_time", "settling_time_floor", "error_floor", "peak_tip_deflection", "peak_tip_deflection_rate",
                "peak_base_velocity", "violations", "max_abs_input", "saturated_samples",
                "steady_state_error", "total_variation_rate", "high_frequency_share")


def _fmt(v) -> str:
    if v is None:
        return "never"
    if isinstance(v, dict):
        return str(sum(v.values()))
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table_text(metrics: dict, labels: dict) -> str:
    """A fixed-width table, one row per controller."""
    head = ["controller", "settle (s)", "settle/floor (s)", "floor (m)", "|w| (m)", "|w'| (m/s)", "|pb'| (m/s)", "outside X",
            "max|u| (V)", "saturated", "ss error (m)", "u TV 0-1s (V/s)", "u >150Hz"]
    rows = [[labels.get(n, n)] + [_fmt(m[k]) for k in SUMMARY_KEYS] for n, m in metrics.items()]
    w = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
    line = lambda r: "  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r))
    return "\n".join([line(head), line(["-" * x for x in w])] + [line(r) for r in rows])


#: Columns of the equal-safety table (:func:`equal_safety_rows`).
EQUAL_SAFETY_HEAD = ("controller", "time scale", "v (m/s)", "a (m/s^2)", "j (m/s^3)",
                     "reference (s)", "settle nominal (s)", "settle (s)", "settle/floor (s)",
                     "outside X", "limited by")


def equal_safety_rows(fastest: dict, metrics: dict, labels: dict) -> list:
    """What C1 buys in move time at equal safety: C1, and each tuned baseline as configured and
    at its fastest tuning inside X (:class:`~flexbeam.baselines.fastest.FastestTuning`), as
    rows of :data:`EQUAL_SAFETY_HEAD` (text cells). ``metrics`` is the comparison's summary."""
    def run(name):
        m = metrics.get(name)
        if m is None:
            return ["-", "-", "-"]
        return [_fmt(m["settling_time"]), _fmt(m["settling_time_floor"]),
                str(sum(m["violations"].values()))]

    rows = []
    if "c1" in metrics:
        rows.append([labels.get("c1", "c1"), "-", "-", "-", "-", "-", "-", *run("c1"), "-"])
    for n, ft in fastest.items():
        rows.append([labels.get(n, n), "1", "-", "-", "-", "-", "-", *run(n), "-"])
        if not ft.feasible:
            rows.append([f"{labels.get(n, n)}, fastest in X", "none found", "-", "-", "-", "-",
                         "-", "-", "-", "-", ft.limited_by])
            continue
        lim = ft.limits
        rows.append([labels.get(f"{n}_fastest", f"{n}_fastest"), f"{ft.scale:.4g}",
                     f"{lim['vmax']:.4g}", f"{lim['amax']:.4g}",
                     f"{lim['jmax']:.4g}" if "jmax" in lim else "-", f"{ft.move_time:.4g}",
                     _fmt(ft.settling_time), *run(f"{n}_fastest"), ft.limited_by])
    return rows


def equal_safety_text(fastest: dict, metrics: dict, labels: dict) -> str:
    """:func:`equal_safety_rows` as a fixed-width table ('' without tunings)."""
    rows = equal_safety_rows(fastest, metrics, labels)
    if not fastest:
        return ""
    w = [max(len(r[i]) for r in rows + [list(EQUAL_SAFETY_HEAD)])
         for i in range(len(EQUAL_SAFETY_HEAD))]
    line = lambda r: "  ".join(c.rjust(w[i]) if i else c.ljust(w[i]) for i, c in enumerate(r))
    return "\n".join([line(EQUAL_SAFETY_HEAD), line(["-" * x for x in w])]
                     + [line(r) for r in rows])


def equal_safety_html(fastest: dict, metrics: dict, labels: dict) -> str:
    """:func:`equal_safety_rows` as an HTML section ('' without tunings)."""
    import html

    if not fastest:
        return ""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in EQUAL_SAFETY_HEAD)
    body = "".join("<tr><th>" + html.escape(r[0]) + "</th>"
                   + "".join(f"<td>{html.escape(c)}</td>" for c in r[1:]) + "</tr>"
                   for r in equal_safety_rows(fastest, metrics, labels))
    return ("<h2>Move time at equal safety</h2><p>Each industrial move as configured (time "
            "scale 1) and at the largest time scale s of its limits (s v, s<sup>2</sup> a, "
            "s<sup>3</sup> j) for which every move stays inside X on the nominal plant "
            "(bisection; 'settle nominal' on that plant, the other columns on this run).</p>"
            f'<div class="wide"><table class="equal-safety"><tr>{head}</tr>{body}</table></div>')


def write_csv(metrics: dict, path: Path) -> Path:
    import csv

    from ..files import atomic_write

    with atomic_write(path, "w", newline="") as f:
        wr = csv.writer(f)
        iv = SUMMARY_KEYS.index("violations")
        wr.writerow(["controller", *SUMMARY_KEYS[:iv], "violations_total",
                     *[f"violations_{k}" for k in next(iter(metrics.values()))["violations"]],
                     *SUMMARY_KEYS[iv + 1:]])
        for n, m in metrics.items():
            v = m["violations"]
            wr.writerow([n, *[m[k] for k in SUMMARY_KEYS[:iv]], sum(v.values()), *v.values(),
                         *[m[k] for k in SUMMARY_KEYS[iv + 1:]]])
    return path


def write_html(metrics: dict, labels: dict, figures: list[Path], path: Path, title: str,
               notes: list[str], sections: list[str] | None = None) -> Path:
    """One self-contained page: the table, the HTML ``sections`` after it and the PNG figures
    embedded as data URIs."""
    import html

    rows = []
    for n, m in metrics.items():
        cells = "".join(f"<td>{html.escape(_fmt(m[k]))}</td>" for k in SUMMARY_KEYS)
        rows.append(f"<tr><th>{html.escape(labels.get(n, n))}</th>{cells}</tr>")
    head = "".join(f"<th>{html.escape(k.replace('_', ' '))}</th>" for k in SUMMARY_KEYS)
    imgs = [embedded_png(p) for p in figures if p.suffix == ".png"]
    note_html = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    body = (f"<ul>{note_html}</ul><div class=\"wide\"><table><tr><th>controller</th>{head}</tr>"
            f"{''.join(rows)}</table></div>{''.join(sections or [])}{''.join(imgs)}<details><summary>metrics (JSON)</summary><pre>"
            f"{html.escape(json.dumps(metrics, indent=1))}</pre></details>")
    from ..files import atomic_write

    with atomic_write(path) as fh:
        fh.write(html_page(title, body))
    return path


def embedded_png(path: Path, caption: str | None = None) -> str:
    """A ``<figure>`` with the PNG at ``path`` inside it as a data URI."""
    import base64
    import html

    data = base64.b64encode(Path(path).read_bytes()).decode()
    cap = html.escape(caption if caption is not None else Path(path).stem)
    return (f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(Path(path).stem)}">'
            f"<figcaption>{cap}</figcaption></figure>")


def html_page(title: str, body: str) -> str:
    """The self-contained page shell of flexbeam's reports (``body`` is HTML)."""
    import html

    return f"""<!doctype html><html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}img{{max-width:100%}}
.wide{{overflow-x:auto}}.wide table{{font-size:85%}}</style></head>
<body><h1>{html.escape(title)}</h1>{body}</body></html>"""
