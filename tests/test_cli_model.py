"""`flexbeam model`: table, JSON keys and values, plot."""

import json
import subprocess
import sys

import numpy as np

from conftest import CONFIGS


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flexbeam.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_model_json_keys_and_values():
    r = _cli("model", str(CONFIGS / "hiwin-switching.toml"), "--modes", "3", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("beta", "omega_theory", "omega", "phi_tip", "Mq"):
        assert len(d[k]) == 3
    assert np.shape(d["A"]) == (8, 8) and len(d["B"]) == 8 and len(d["C"]) == 8
    assert abs(d["beta"][0] - 1.87510407) < 1e-8 and d["omega"] == [72.5, 490.0, 1567.0]
    assert abs(d["Mb"] - 15.1031616) < 1e-6


def test_model_default_modes_and_table():
    r = _cli("model", str(CONFIGS / "hiwin-switching.toml"))
    assert r.returncode == 0 and "1.87510407" in r.stdout and "open-loop eigenvalues" in r.stdout


def test_model_plot(tmp_path):
    out = tmp_path / "sub" / "modes.png"
    r = _cli("model", str(CONFIGS / "hiwin-switching.toml"), "--modes", "4", "--plot", str(out))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
