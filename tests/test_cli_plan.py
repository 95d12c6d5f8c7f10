"""`flexbeam plan`: JSON keys, bad arguments."""

import json
import subprocess
import sys

from conftest import CONFIGS


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flexbeam.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_plan_json(tmp_path):
    out = tmp_path / "plan.png"
    r = _cli("plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.4", "--sample-period", "0.02",
             "--json", "--plot", str(out))
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert {"t_f", "steps", "sample_period", "solve_time_s", "status", "u_r", "x_r", "peak"} <= set(d)
    assert d["status"] == "optimal" and d["sample_period"] == 0.02
    assert len(d["u_r"]) == d["steps"] and len(d["x_r"]) == d["steps"] + 1
    assert abs(d["t_f"] - 0.02 * d["steps"]) < 1e-12
    assert set(d["peak"]) == {"tip_deflection", "tip_deflection_rate", "base_position",
                              "base_velocity"}
    assert d["peak"]["tip_deflection_rate"] <= 0.05 + 1e-9
    assert out.stat().st_size > 10_000


def test_plan_from_state_and_errors():
    r = _cli("plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.1", "--from", "0,0,0.3,0",
             "--sample-period", "0.02", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["x_r"][0] == [0, 0, 0.3, 0]
    r = _cli("plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.1", "--from", "0,0")
    assert r.returncode == 2 and "--from = '0,0': must be 4" in r.stderr and "Traceback" not in r.stderr
    r = _cli("plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.1", "--sample-period", "-1")
    assert r.returncode == 2 and "--sample-period" in r.stderr
    r = _cli("plan", str(CONFIGS / "hiwin-switching.toml"), "--target", "0.9", "--sample-period", "0.02")
    assert r.returncode == 2 and "--target = 0.9: must lie in X'" in r.stderr
