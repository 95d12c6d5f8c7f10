"""The README's Python code runs as written, with top-level names only."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _python_blocks():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_readme_has_python_and_it_imports_only_flexbeam():
    blocks = _python_blocks()
    assert blocks
    for code in blocks:
        imports = re.findall(r"^\s*(?:from|import)\s+([\w.]+)", code, flags=re.M)
        assert all(name == "flexbeam" for name in imports), imports


@pytest.mark.parametrize("index", range(len(_python_blocks())))
def test_the_readme_python_runs(index, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(_python_blocks()[index], f"README.md python block {index}", "exec"), {})
    out = capsys.readouterr().out
    assert "0.5 optimal" in out or index > 0          # the default plans 0.4 m in 0.50 s (N44)
