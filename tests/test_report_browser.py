"""The comparison report in a real browser: headless Chromium loads report.html, every figure
decodes (naturalWidth > 0), the tables lay out, no script or console error; a screenshot is kept.

`make test` installs Debian's chromium when it is missing (the `chromium` target). The page is
checked through Chromium's own command line (``--dump-dom`` after the load event, with a probe
script added to a copy of the page), so no browser download or driver package is needed.
"""

import html
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from conftest import ROOT

CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))
                 if p), None)
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed "
                                    "(make test installs it with apt-get)")
#: Where the screenshot of the report is kept (build/ is ignored by git).
SCREENSHOT = ROOT / "build" / "test-artefacts" / "report-screenshot.png"

#: First in <head>: records script errors, failed resources (capture phase) and console.error.
HEAD_PROBE = """<script>window.__errors = [];
window.addEventListener('error', function (e) {
  var t = e.target && e.target !== window ? (e.target.tagName + ' failed to load') : e.message;
  window.__errors.push(String(t)); }, true);
window.addEventListener('unhandledrejection', function (e) {
  window.__errors.push('unhandled rejection: ' + e.reason); });
var __ce = console.error; console.error = function () {
  window.__errors.push('console.error: ' + Array.prototype.join.call(arguments, ' '));
  return __ce.apply(console, arguments); };</script>"""
#: Last in <body>: after the load event, what rendered, as JSON in <pre id="flexbeam-check">.
BODY_PROBE = """<script>window.addEventListener('load', function () {
  var r = {images: [], tables: [], errors: window.__errors};
  document.querySelectorAll('img').forEach(function (i) {
    r.images.push({alt: i.alt, naturalWidth: i.naturalWidth, complete: i.complete,
                   width: i.getBoundingClientRect().width}); });
  document.querySelectorAll('table').forEach(function (t) {
    var b = t.getBoundingClientRect();
    r.tables.push({rows: t.rows.length, cells: t.rows[t.rows.length - 1].cells.length,
                   width: b.width, height: b.height}); });
  var p = document.createElement('pre'); p.id = 'flexbeam-check';
  p.textContent = JSON.stringify(r); document.body.appendChild(p); });</script>"""


def _chromium(tmp_path, *args):
    r = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                        "--hide-scrollbars", f"--user-data-dir={tmp_path / 'chromium-profile'}",
                        *args], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def check_in_browser(page, tmp_path) -> dict:
    """Load a copy of ``page`` with the probes in Chromium; what rendered and the errors."""
    text = page.read_text(encoding="utf-8")
    assert text.count("<head>") == 1 and text.count("</body>") == 1
    probe = tmp_path / f"probe-{page.name}"
    probe.write_text(text.replace("<head>", "<head>" + HEAD_PROBE).replace(
        "</body>", BODY_PROBE + "</body>"), encoding="utf-8")
    dom = _chromium(tmp_path, "--window-size=1100,2000", "--virtual-time-budget=20000",
                    "--dump-dom", probe.as_uri())
    m = re.search(r'<pre id="flexbeam-check">(.*?)</pre>', dom, re.S)
    assert m, "the probe did not run (no load event?): " + dom[-500:]
    return json.loads(html.unescape(m.group(1)))


@needs_chromium
def test_the_check_sees_a_broken_image_and_a_script_error(tmp_path):
    """The probe can fail: a corrupted PNG, a missing file and a throwing script are reported."""
    from flexbeam.analysis.report import html_page

    body = ('<table><tr><td>1</td></tr></table>'
            '<img alt="bad" src="data:image/png;base64,iVBORw0KGgoAAAAN">'
            '<img alt="missing" src="no-such-file.png">'
            '<script>undefined_function_of_the_report();</script>'
            '<script>console.error("boom")</script>')
    page = tmp_path / "bad.html"
    page.write_text(html_page("bad", body))
    r = check_in_browser(page, tmp_path)
    assert [i["naturalWidth"] for i in r["images"]] == [0, 0]
    assert any("undefined_function_of_the_report" in e for e in r["errors"])
    assert any("IMG failed to load" in e for e in r["errors"])
    assert "console.error: boom" in r["errors"]
    assert r["tables"][0]["rows"] == 1 and r["tables"][0]["height"] > 0


@pytest.fixture(scope="module")
def report(hiwin, tmp_path_factory):
    """A real comparison report: every controller and the fastest tunings, 3 s (one move)."""
    from flexbeam.analysis.compare import compare, write_comparison
    from flexbeam.simulation import parse_disturbance, parse_target

    out = tmp_path_factory.mktemp("report")
    c = compare(hiwin, duration=3.0, target=parse_target("square:0,0.4@15"),
                disturbance=parse_disturbance("none", hiwin.disturbance_bound))
    figs = write_comparison(c, hiwin, out)
    saved = json.loads((out / "fastest.json").read_text())
    assert {k: v["scale"] for k, v in saved.items()} == {k: v.scale for k, v in c.fastest.items()}
    return out / "report.html", c, figs


@needs_chromium
def test_the_report_renders_in_chromium(report, tmp_path):
    page, comparison, figs = report
    r = check_in_browser(page, tmp_path)
    pngs = [p for p in figs if p.suffix == ".png"]
    assert len(pngs) == 4
    assert [i["alt"] for i in r["images"]] == [p.stem for p in pngs]
    for i in r["images"]:
        assert i["complete"] and i["naturalWidth"] > 0 and i["width"] > 0, i
    assert r["errors"] == []
    metrics, equal = r["tables"]
    assert metrics["rows"] == 1 + len(comparison.metrics) == 11
    assert equal["rows"] == 1 + 1 + 2 * len(comparison.fastest)
    for t in (metrics, equal):
        assert t["height"] > 20 * t["rows"] and t["width"] > 300


@needs_chromium
def test_a_screenshot_of_the_report_is_kept(report, tmp_path):
    from matplotlib.image import imread

    page, _, _ = report
    SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
    SCREENSHOT.unlink(missing_ok=True)
    _chromium(tmp_path, "--window-size=1100,4200", f"--screenshot={SCREENSHOT}",
              page.as_uri())
    img = imread(SCREENSHOT)
    assert img.shape[:2] == (4200, 1100)
    assert np.std(img[..., :3]) > 0.05              # not a blank page: text, table, figures
    print(f"report screenshot: {SCREENSHOT}")
