"""DAQP built for this CPU beside its wheel: the same minimum horizons and plans to 1e-9 u_bar, and results keyed apart."""

import sys
from pathlib import Path

import numpy as np
import pytest

from flexbeam.cache import distribution_version, module_build
from flexbeam.outer.replanner import _solver_versions
from flexbeam.outer.setup import planner_for
from flexbeam.solver_builds import daqp_build, load_daqp, using_daqp

# the horizon table's tests' design, and their seeded mid-move replans
from test_outer_horizon_table import _mid_move_replans, design  # noqa: F401

NATIVE = Path(__file__).resolve().parents[1] / "build" / "daqp-native"


@pytest.fixture(scope="module")
def native():
    if not (NATIVE / ".stamp").exists():
        pytest.fail(f"{NATIVE} holds no DAQP build: `make test` makes it "
                    "(`make daqp-native-build` alone; it needs the package index and a C "
                    "compiler)")
    return load_daqp(NATIVE)


def _installed_from_a_wheel() -> bool:
    """Whether the installed DAQP is a wheel from the index (a manylinux tag), not a build
    of its source here (``make native-daqp``)."""
    import importlib.metadata as md

    tags = md.distribution("daqp").read_text("WHEEL") or ""
    return "manylinux" in tags or "musllinux" in tags


def test_the_native_build_is_another_build_of_the_installed_version(native):
    """The build beside the wheel is DAQP's installed version from another file, and
    :func:`using_daqp` puts it in place of ``import daqp`` for its block only."""
    import daqp as wheel

    inside = []
    with using_daqp(native):
        import daqp

        inside.append(daqp)
        built = module_build("daqp")
    assert inside == [native] and sys.modules["daqp"] is wheel
    installed = module_build("daqp")
    if _installed_from_a_wheel():        # else `make native-daqp` installed a build alike
        assert built != installed
    # the version is read beside each module: the side build's own metadata says it
    side = (NATIVE / f"daqp-{distribution_version('daqp')}.dist-info" / "METADATA")
    assert side.is_file(), f"{NATIVE} holds another DAQP version than the installed one"
    assert built.split("+")[0] == installed.split("+")[0] == distribution_version("daqp")
    with pytest.raises(RuntimeError), using_daqp(native):
        raise RuntimeError("the wheel comes back after an error too")
    assert sys.modules["daqp"] is wheel


def test_the_native_build_plans_as_the_wheel(hiwin, design, native, monkeypatch):
    """Seeded rest-to-rest moves and mid-move replans, each solved with the wheel and with
    the native build from the same hints: the same status and minimum horizon, the plans
    within 1e-9 u_bar (N47, session 19, measured 1.1e-12 V on 160 plans)."""
    planner, _ = planner_for(hiwin, design=design)
    driver, _ = planner_for(hiwin, design=design)
    g = planner.grid
    rng = np.random.default_rng(19)
    problems = [(g.rest_state(a), b) for a, b in rng.uniform(g.lower[2], g.upper[2], (12, 2))]
    problems += _mid_move_replans(driver, hiwin, seeds=((21, 0.2), (22, 0.1)), targets=10)
    assert len(problems) >= 12 + 15
    calls = []                           # the native build's solves are counted
    solve = native.solve
    monkeypatch.setattr(native, "solve", lambda *a, **k: calls.append(1) or solve(*a, **k))
    plans = {}
    for build in ("wheel", "native"):
        out = []
        for x0, target in problems:
            planner.reset()
            if build == "native":
                with using_daqp(native):
                    out.append(planner.solve(x0, target))
            else:
                out.append(planner.solve(x0, target))
        plans[build] = out
    assert len(calls) >= len(problems)
    for a, b in zip(plans["wheel"], plans["native"]):
        assert (a.status, a.steps) == (b.status, b.steps)
        assert np.max(np.abs(a.u - b.u), initial=0.0) <= 1e-9 * g.budget


def test_what_a_build_computed_is_keyed_on_the_build(native):
    """The prepared plans' key (and the reach and horizon tables', by the same
    :func:`~flexbeam.cache.module_build`) holds DAQP's build, not its version alone: the
    keys of the two builds differ, so a cache written with one is not read with the
    other."""
    wheel_key = _solver_versions()
    with using_daqp(native):
        native_key = _solver_versions()
    assert wheel_key != native_key and wheel_key[1] == native_key[1]
    assert _solver_versions() == wheel_key


def test_a_folder_without_daqp_is_named(tmp_path):
    """Also a folder with another Python's build only: this interpreter's suffix is needed."""
    (tmp_path / "daqp.cpython-27-x86_64-linux-gnu.so").write_bytes(b"not this ABI")
    with pytest.raises(FileNotFoundError, match=f"folder = '{tmp_path}'.*no DAQP extension"):
        load_daqp(tmp_path)


def test_the_build_in_use_is_named(native):
    """``daqp_build`` reads the platform tag beside the module in use: the index's wheel (a
    manylinux tag) or a build of the source here (a plain linux tag), with the version."""
    version = distribution_version("daqp")
    with using_daqp(native):
        assert daqp_build().startswith(f"DAQP {version}, built here (linux_")
    if _installed_from_a_wheel():
        assert daqp_build().startswith(f"DAQP {version}, wheel (m")     # many- or musllinux
    else:
        assert daqp_build().startswith(f"DAQP {version}, built here (linux_")
