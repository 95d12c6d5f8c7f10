"""Shared fixtures: configurations, and the size of the slow tier."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def slow_scale() -> float:
    """Fraction of the full size the slow tier runs at (CI sets FLEXBEAM_SLOW_SCALE)."""
    return float(os.environ.get("FLEXBEAM_SLOW_SCALE", "1.0"))


@pytest.fixture(scope="session")
def hiwin():
    from flexbeam import load_config

    return load_config(CONFIGS / "hiwin.toml")


@pytest.fixture(scope="session")
def hiwin_paper():
    from flexbeam import load_config

    return load_config(CONFIGS / "hiwin-paper.toml")


@pytest.fixture
def raw_hiwin():
    """The HIWIN configuration as a mutable dict (for bad-input cases)."""
    import tomllib

    return tomllib.loads((CONFIGS / "hiwin.toml").read_text())
