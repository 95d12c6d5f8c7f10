"""`flexbeam design`: report, JSON keys, exit codes 0 (certified) / 1 (not) / 2 (bad input)."""

import json
import subprocess
import sys

import pytest

from conftest import CONFIGS

KEYS = {"K", "closed_loop_poles", "P", "PB", "epsilon", "c1", "c2", "c2_limit_input",
        "c2_limit_state", "reference_input_limit", "steady_state_bound", "spillover_poles",
        "certified", "checks"}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flexbeam.cli", *args], capture_output=True,
                          text=True, timeout=900)


def test_design_certified_json():
    r = _cli("design", str(CONFIGS / "hiwin-switching.toml"), "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert KEYS <= set(d)
    assert d["certified"] is True and all(c["ok"] for c in d["checks"])
    assert set(d["checks"][0]) == {"name", "value", "limit", "ok"}
    assert len(d["closed_loop_poles"]) == 4 and all(len(p) == 2 for p in d["closed_loop_poles"])
    assert len(d["spillover_poles"]) == 9          # 3-mode truth plant + integrator
    assert 0 < d["reference_input_limit"] < 10 - 2.2222 and d["c2"] < d["c2_limit_input"]


def test_design_paper_literal_fails_with_names_and_numbers():
    r = _cli("design", str(CONFIGS / "hiwin-paper.toml"))
    assert r.returncode == 1
    assert "NOT CERTIFIED" in r.stdout and "FAILED c2_input" in r.stdout
    assert "0.5 < 0.359603 does not hold" in r.stdout
    assert "proposal (same K, Q)" in r.stdout and "-> certifies" in r.stdout
    j = json.loads(_cli("design", str(CONFIGS / "hiwin-paper.toml"), "--json").stdout)
    assert j["certified"] is False
    assert {c["name"] for c in j["checks"] if not c["ok"]} >= {"c2_input", "spillover_continuous"}


@pytest.mark.parametrize("edit,message", [
    ("gains = [38.0, 38.0, 12000.0, 150.0]", None),
    ("gains = [-38.0, -38.0, -12000.0, -150.0]", "A - BK is not Hurwitz"),
    ("gains = [38.0, 38.0]", "inner.gains = [38.0, 38.0]: must have exactly 4 entries"),
])
def test_design_bad_input_exit_2(tmp_path, edit, message):
    text = (CONFIGS / "hiwin-switching.toml").read_text().replace("gains = [38.0, 38.0, 12000.0, 150.0]", edit)
    f = tmp_path / "c.toml"
    f.write_text(text)
    r = _cli("design", str(f))
    if message is None:
        assert r.returncode == 0
    else:
        assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
