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

    return load_config(CONFIGS / "hiwin-switching.toml")


@pytest.fixture(scope="session")
def hiwin_paper():
    from flexbeam import load_config

    return load_config(CONFIGS / "hiwin-paper.toml")


@pytest.fixture
def raw_hiwin():
    """The HIWIN configuration as a mutable dict (for bad-input cases)."""
    import tomllib

    return tomllib.loads((CONFIGS / "hiwin-switching.toml").read_text())


def estimator_law_inputs(rng, largest: float = -3.0):
    """One seeded sample for the inner law on the estimated state: the measurement
    ``y = (w, p_b)``, the reference ``x_r`` (q1, q1', p_b, p_b') and ``u_r``, at a random scale
    between 1e-7 and 10**largest."""
    import numpy as np

    scale = 10.0 ** rng.uniform(-7, largest)
    y = rng.normal(0, scale, 2)
    x_r = rng.normal(0, scale, 4) * np.array([1.0 / 6.2, 100.0, 1.0, 100.0])
    return y, x_r, rng.uniform(-4, 4)


@pytest.fixture(scope="session", autouse=True)
def _fastest_cache(tmp_path_factory):
    """The tests' cache (flexbeam.cache; the fastest tunings of flexbeam.baselines.fastest
    too): a fresh folder, not the user's ~/.cache, so that every run of the suite computes
    what it checks (the CLI tests inherit it through the environment). One folder per run,
    shared by the xdist workers (beside their own base folders, in the run's base folder:
    pytest makes that fresh for every run), so that each value is computed once per run
    (flexbeam.cache writes atomically; tests/test_cache.py has two writers of one entry)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent                     # the run's folder, above popen-gw0, gw1, ...
    folder = base / "flexbeam-cache"
    folder.mkdir(exist_ok=True)
    os.environ["FLEXBEAM_CACHE"] = str(folder)
