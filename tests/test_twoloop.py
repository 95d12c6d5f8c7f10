"""flexbeam.TwoLoop, the front door: the same numbers as the functions it wraps, clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import flexbeam

ROOT = Path(__file__).resolve().parents[1]
HIWIN = ROOT / "configs" / "hiwin-switching.toml"


@pytest.fixture(scope="module")
def c1():
    return flexbeam.TwoLoop.from_config(HIWIN)


def test_top_level_names_resolve_and_are_listed():
    for name in flexbeam.__all__:
        assert getattr(flexbeam, name) is not None
    assert "TwoLoop" in dir(flexbeam)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        flexbeam.nope  # noqa: B018


def test_twoloop_equals_the_functions_it_wraps(c1):
    cfg = flexbeam.load_config(HIWIN)
    design = flexbeam.design_inner(cfg)
    planner, _ = flexbeam.planner_for(cfg, design=design)
    assert np.array_equal(c1.design.K, design.K) and c1.lemma_1_certified == design.certified
    plan = c1.plan(0.4)
    ref = planner.solve(planner.grid.rest_state(0.0), 0.4)
    assert plan.status == ref.status and np.array_equal(plan.u, ref.u)
    run = c1.simulate(duration=0.5, target=0.4, disturbance="constant:1.0")
    ref_run = flexbeam.simulate_c1(cfg, duration=0.5, target=flexbeam.parse_target("0.4"),
                                   disturbance=flexbeam.parse_disturbance("constant:1.0", 2.2),
                                   design=design)
    assert np.array_equal(run.log["u"], ref_run.log["u"])


def test_twoloop_errors_name_the_problem(c1, tmp_path):
    with pytest.raises(flexbeam.ConfigError):
        flexbeam.TwoLoop.from_config(tmp_path / "missing.toml")
    bad = tmp_path / "law.npz"
    bad.write_bytes(b"not a law")
    with pytest.raises(flexbeam.LawFileError):
        flexbeam.TwoLoop.from_config(HIWIN, law=bad)
    with pytest.raises(ValueError, match="--disturbance"):
        c1.simulate(duration=0.1, disturbance="wobble")
    cfg = flexbeam.parse_config(__import__("tomllib").loads(HIWIN.read_text()))
    with pytest.raises(ValueError, match="not a file"):
        flexbeam.TwoLoop.from_config(cfg).campaign(
            ROOT / "configs" / "campaigns" / "held.toml", cases=2)


def test_twoloop_compare_equals_the_cli(c1, tmp_path):
    """TwoLoop.compare and `flexbeam compare` share the library: same metrics file."""
    import json

    from flexbeam.cli import main

    res = c1.compare(duration=1.0, target="step:0.4", out=tmp_path / "api")
    assert set(res.metrics) >= {"c1", "zvd"} and "C1" in res.labels["c1"]
    assert main(["compare", str(HIWIN), "--duration", "1", "--target", "step:0.4", "--out",
                 str(tmp_path / "cli")]) == 0
    a = json.loads((tmp_path / "api" / "metrics.json").read_text())
    b = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    assert a == b
    assert (tmp_path / "api" / "report.html").is_file()


def test_run_campaign_checks_the_spec_against_the_config_as_the_cli_does():
    from dataclasses import replace

    spec = flexbeam.load_spec(ROOT / "configs" / "campaigns" / "held.toml")
    text = HIWIN.read_text()
    with pytest.raises(ValueError, match=r"\[campaign\] target = \[0.0, 0.9\]"):
        flexbeam.run_campaign(text, str(HIWIN), replace(spec, target=(0.0, 0.9)), cases=1,
                              seed=0, controllers=["c1"], workers=1)


def test_twoloop_with_an_explicit_law_serves_periods_from_it(tmp_path):
    """A law built for the config (on the replanning grid) is accepted and used by
    simulate; a law built for another budget is refused by name. The outer loop with a law
    is the C controller's (law, rest, tail, brake, hold): a sampled law that has no region at
    the move's start leaves the reference braked at rest (no move), as on a target."""
    from flexbeam.outer.explicit import build_explicit_law

    cfg = flexbeam.load_config(HIWIN)
    planner, _ = flexbeam.planner_for(cfg, sample_period=cfg.outer.period)
    demo = build_explicit_law(planner, samples=0, trajectory_moves=0, moves_between=(0.0, 0.4),
                              seed=1, progress=False)
    run = flexbeam.TwoLoop.from_config(HIWIN, law=demo.save(tmp_path / "demo.npz")).simulate(
        duration=1.0, target=0.4)
    assert run.explicit is not None and run.explicit["served"] > 0
    assert abs(run.log["tip_position"][-1] - 0.4) < 1e-4
    law = build_explicit_law(planner, samples=30, trajectory_moves=4, seed=2, progress=False)
    path = law.save(tmp_path / "law.npz")
    sparse = flexbeam.TwoLoop.from_config(HIWIN, law=path).simulate(duration=1.0, target=0.4)
    e = sparse.explicit
    assert e["served"] == 0 and e["braked"] == e["periods"] == 50, e
    assert np.max(np.abs(sparse.log["u_r"])) == 0.0
    other = tmp_path / "other.toml"
    other.write_text(HIWIN.read_text().replace("input_limit = 10.0", "input_limit = 9.0"))
    with pytest.raises(flexbeam.LawFileError):
        flexbeam.TwoLoop.from_config(other, law=path)
