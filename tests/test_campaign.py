"""Campaigns: seeded cases, the same table whatever the workers, replay, Dask (with a killed worker)."""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexbeam.campaign import (CampaignSpec, Controllers, assumptions, load_spec, run_campaign,
                               run_case, truth_config,
                               sample_case, spec_from_dict, write_table)
from flexbeam.cli import main
from flexbeam.config import ConfigError

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"
TEXT = CONFIG.read_text()
SMALL = spec_from_dict({"duration": 0.6})


def _table(run, path):
    write_table(run.rows, path)
    return path.read_text()


def test_cases_are_seeded_per_case_and_within_the_spec():
    a = [sample_case(CampaignSpec(), 7, i, 3) for i in range(200)]
    b = [sample_case(CampaignSpec(), 7, i, 3) for i in reversed(range(200))][::-1]
    assert a == b
    assert sample_case(CampaignSpec(), 8, 0, 3) != a[0]
    s = CampaignSpec()
    for c in a:
        assert c.shape in s.shapes and s.level[0] <= c.level <= s.level[1]
        assert all(abs(m) <= s.frequency_mismatch for m in c.mismatch) and len(c.mismatch) == 3
        assert s.coulomb_friction[0] <= c.coulomb_friction <= s.coulomb_friction[1]
        assert s.start[0] <= c.start <= s.start[1] and np.isfinite(c.seed)
    assert len({c.shape for c in a}) == len(s.shapes)


@pytest.mark.parametrize("table,message", [
    ({"level": [2.0, 1.0]}, "level = [2.0, 1.0]: must be [min, max]"),
    ({"shapes": ["sine", "gust"]}, "shapes = ['sine', 'gust']: must be a non-empty list"),
    ({"frequency_mismatch": 1.5}, "frequency_mismatch = 1.5: must be in [0, 1)"),
    ({"duration": 0}, "duration = 0: must be > 0 and <= 600 s"),
    ({"duration": 1e5}, "duration = 100000.0: must be > 0 and <= 600 s"),
    ({"duration": float("inf")}, "duration = inf: must be > 0"),
    ({"level": [0.0, 1e308]}, "level = [0.0, 1e+308]: must lie within +-100"),
    ({"coulomb_friction": [0.0, 1e308]}, "must lie within +-100000"),
    ({"start": [-1e308, 0.0]}, "must lie within +-1000"),
    ({"levels": [0, 1]}, "campaign.levels = [0, 1]: unknown key"),
    ({"truth_modes": 0}, "truth_modes = 0: must be an integer in [1, 20]"),
])
def test_bad_spec_names_key_value_and_rule(table, message):
    import re

    with pytest.raises(ConfigError, match=re.escape(message)):
        spec_from_dict(table)


def test_the_table_does_not_depend_on_workers_or_batches(tmp_path):
    kw = dict(cases=6, seed=3, controllers=["c1", "zvd"], progress=False)
    one = run_campaign(TEXT, str(CONFIG), SMALL, workers=1, batch_size=6, **kw)
    two = run_campaign(TEXT, str(CONFIG), SMALL, workers=2, batch_size=1, **kw)
    assert _table(one, tmp_path / "a.csv") == _table(two, tmp_path / "b.csv")
    assert [(r["case_id"], r["controller"]) for r in one.rows] == [
        (i, c) for i in range(6) for c in ("c1", "zvd")]
    for r in one.rows:
        for k in ("peak_tip_deflection", "peak_tip_deflection_rate", "max_abs_input", "iae"):
            assert np.isfinite(r[k]), k
        assert r["violations"] == sum(r[f"violations_{k}"] for k in (
            "tip_deflection", "tip_deflection_rate", "base_position", "base_velocity"))


@pytest.mark.slow
def test_c1_keeps_every_case_with_the_assumptions_inside_x():
    """The issue's goal at test size: C1 on configs/hiwin-switching.toml with the committed held spec
    (1-mode truth, disturbance and friction within d, the sensors varied) has no sample
    outside X in any case whose assumptions hold, while C3 on the same cases leaves X in most
    of them (the cases are demanding). The closing note has the 10^4-case run."""
    from conftest import slow_scale

    spec = load_spec(CONFIG.parent / "campaigns" / "held.toml")
    n = max(40, int(1000 * slow_scale()))
    run = run_campaign(TEXT, str(CONFIG), spec, cases=n, seed=11, controllers=["c1", "c3"],
                       progress=False)
    c1 = [r for r in run.rows if r["controller"] == "c1" and r["assumptions_held"]]
    c3 = [r for r in run.rows if r["controller"] == "c3" and r["assumptions_held"]]
    assert len(c1) >= 0.9 * n and len(c3) == len(c1)
    assert [r["case_id"] for r in c1 if r["violations"]] == []
    assert max(r["peak_tip_deflection_rate"] for r in c1) <= 0.08
    assert sum(r["violations"] > 0 for r in c3) > 0.5 * len(c3)


def test_assumptions_follow_the_disturbance_level_and_the_model():
    ctl = Controllers.build(__import__("flexbeam").load_config(CONFIG))
    exact = spec_from_dict({"duration": 0.3, "frequency_mismatch": 0.0, "truth_modes": 1,
                            "tip_mass_scale": [1.0, 1.0], "coulomb_friction": [0.0, 0.0],
                            "shapes": ["constant"], "level": [0.5, 0.5]})
    row = run_case(ctl, sample_case(exact, 0, 0, 1), "c1", 0.3)
    assert row["assumptions_held"] and row["model_matches"] and row["disturbance_within_bound"]
    over = spec_from_dict({**exact.as_dict(), "level": [1.2, 1.2]})
    row = run_case(ctl, sample_case(over, 0, 0, 1), "c1", 0.3)
    assert not row["disturbance_within_bound"] and not row["assumptions_held"]
    # hiwin-switching.toml declares 3 truth modes, each within +-10 %, and the tip mass within +-10 %
    small = spec_from_dict({**exact.as_dict(), "frequency_mismatch": 0.05, "truth_modes": 3,
                            "tip_mass_scale": [0.95, 1.05]})
    for i in range(5):
        case = sample_case(small, 0, i, 3)
        assert max(abs(m) for m in case.mismatch) <= 0.05
        assert assumptions(ctl, truth_config(ctl.cfg, case), case)["model_matches"]
    big = spec_from_dict({**exact.as_dict(), "frequency_mismatch": 0.3, "truth_modes": 3})
    cases = [sample_case(big, 0, i, 3) for i in range(20)]
    for case in cases:
        expect = all(abs(m) <= 0.10 for m in case.mismatch)
        assert assumptions(ctl, truth_config(ctl.cfg, case), case)["model_matches"] is expect
    assert any(not all(abs(m) <= 0.10 for m in c.mismatch) for c in cases)
    heavy = spec_from_dict({**exact.as_dict(), "tip_mass_scale": [1.2, 1.2]})
    case = sample_case(heavy, 0, 0, 1)
    assert not assumptions(ctl, truth_config(ctl.cfg, case), case)["model_matches"]
    four = spec_from_dict({**exact.as_dict(), "truth_modes": 4})
    assert run_case(ctl, sample_case(four, 0, 0, 4), "c1", 0.3)["model_matches"] is False


def test_spec_files_that_cannot_be_read(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"[campaign]\nduration = 0.5 # \xff\n")
    with pytest.raises(ConfigError, match="cannot be read as UTF-8"):
        load_spec(bad)
    with pytest.raises(ConfigError, match="cannot be read"):
        load_spec(tmp_path)                              # a folder


def cli_campaign_json(tmp_path, capsys, cases: int) -> tuple[dict, Path]:
    """``flexbeam campaign --json`` of :data:`CONFIG`: ``cases`` cases of a 0.6 s spec, seed 5,
    one worker, into ``tmp_path / "camp"``; (the printed summary, that folder)."""
    spec = tmp_path / "spec.toml"
    spec.write_text("[campaign]\nduration = 0.6\n")
    out = tmp_path / "camp"
    assert main(["campaign", str(CONFIG), "--cases", str(cases), "--seed", "5", "--spec",
                 str(spec), "--out", str(out), "--workers", "1", "--json"]) == 0
    return json.loads(capsys.readouterr().out), out


def test_cli_json_summary_replay_and_bad_input(tmp_path, capsys):
    s, out = cli_campaign_json(tmp_path, capsys, 4)
    spec = tmp_path / "spec.toml"
    for k in ("cases", "assumptions_held", "cases_with_violations_when_held",
              "cases_with_violations_when_not_held", "cases_per_second", "results"):
        assert k in s, k
    assert s["cases"] == 4 and Path(s["results"]).exists() and s["cases_per_second"] > 0
    assert (out / "campaign.html").read_text().count("data:image/png;base64") == 3
    # replay a case from its seed: the same metrics as its row
    from flexbeam.campaign import read_table

    row = read_table(out / "results.csv")[2]
    assert main(["simulate", str(CONFIG), "--controller", "c1", "--case-of", str(out), "2",
                 "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    for k in ("peak_tip_deflection", "peak_tip_deflection_rate", "max_abs_input"):
        assert m[k] == row[k], k
    assert sum(m["violations"].values()) == row["violations"]
    # bad input: exit 2 with the parameter named
    assert main(["campaign", str(CONFIG), "--cases", "2", "--controllers", "c1,c9",
                 "--out", str(out)]) == 2
    assert "--controllers = 'c1,c9'" in capsys.readouterr().err
    spec.write_text("[campaign]\nlevel = [1, 0]\n")
    assert main(["campaign", str(CONFIG), "--cases", "2", "--spec", str(spec),
                 "--out", str(out)]) == 2
    assert "level = [1, 0]" in capsys.readouterr().err
    assert main(["simulate", str(CONFIG), "--controller", "c1", "--case-of", str(out),
                 "99"]) == 2
    assert "cases 0..3" in capsys.readouterr().err
    assert load_spec(None) == CampaignSpec()


# ---------------------------------------------------------------------- Dask on 127.0.0.1
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_cluster(tmp_path):
    """A real scheduler and two single-threaded workers (no nanny: killing one kills it)."""
    dask = str(Path(sys.executable).parent / "dask")
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, cwd=tmp_path)]
    workers = []
    try:
        from distributed import Client

        for _ in range(60):
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                    break
            except OSError:
                time.sleep(0.25)
        for _ in range(2):
            workers.append(subprocess.Popen(
                [dask, "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path))
        with Client(addr, timeout="20s") as c:
            c.wait_for_workers(2, timeout=60)
        yield addr, workers
    finally:
        for p in workers + procs:
            p.kill()
            p.wait(timeout=30)


def test_dask_cluster_gives_the_local_table_even_when_a_worker_dies(dask_cluster, tmp_path):
    addr, workers = dask_cluster
    kw = dict(cases=16, seed=11, controllers=["c1"], progress=False, batch_size=1)
    local = run_campaign(TEXT, str(CONFIG), SMALL, workers=1, **kw)
    remote = run_campaign(TEXT, str(CONFIG), SMALL, scheduler=addr, **kw)
    assert remote.workers == 2 and remote.where == addr
    assert _table(local, tmp_path / "l.csv") == _table(remote, tmp_path / "r.csv")
    # kill one worker while the campaign runs: its tasks are run again on the other
    killed_at = []

    def kill(done, total):
        if done >= 4 and not killed_at:
            workers[0].kill()
            workers[0].wait(timeout=30)
            killed_at.append(done)

    again = run_campaign(TEXT, str(CONFIG), SMALL, scheduler=addr, on_progress=kill,
                         **{**kw, "seed": 12, "cases": 40})
    assert killed_at and killed_at[0] < 40, "the worker was not killed during the campaign"
    assert workers[0].poll() is not None
    ref = run_campaign(TEXT, str(CONFIG), SMALL, workers=1, **{**kw, "seed": 12, "cases": 40})
    assert _table(again, tmp_path / "k.csv") == _table(ref, tmp_path / "kr.csv")


def test_unreachable_scheduler_is_a_usage_error(tmp_path, capsys):
    port = _free_port()
    assert main(["campaign", str(CONFIG), "--cases", "1", "--scheduler",
                 f"tcp://127.0.0.1:{port}", "--out", str(tmp_path)]) == 2
    assert f"--scheduler = 'tcp://127.0.0.1:{port}'" in capsys.readouterr().err


def test_a_scheduler_without_the_dask_extra_says_how_to_install_it(tmp_path, capsys,
                                                                    monkeypatch):
    """`distributed` is the optional extra `flexbeam[dask]`: without it, --scheduler is a usage
    error that names the extra (exit 2), and local campaigns do not need it."""
    monkeypatch.setitem(sys.modules, "distributed", None)      # import distributed fails
    assert main(["campaign", str(CONFIG), "--cases", "1", "--scheduler",
                 "tcp://127.0.0.1:8786", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err
    assert "flexbeam[dask]" in err and "Traceback" not in err
    assert main(["campaign", str(CONFIG), "--cases", "2", "--workers", "1",
                 "--out", str(tmp_path / "b")]) == 0


def test_degradation_groups_partition_the_cases():
    from flexbeam.campaign.summary import degradation

    rows = []
    for i, (level, within, matches) in enumerate([(0.0, True, True), (0.5, True, True),
                                                  (1.0, True, False), (1.2, False, True),
                                                  (1.5, False, False), (0.7, True, True)]):
        rows.append(dict(case_id=i, level=level, disturbance_within_bound=within,
                         model_matches=matches, spillover_stable=True,
                         assumptions_held=within and matches, violations=i % 2,
                         peak_tip_deflection_rate=0.01 * (i + 1),
                         peak_tip_deflection=1e-3 * (i + 1)))
    g = degradation(rows)
    assert {k: v["cases"] for k, v in g["by_assumption"].items()} == {
        "held": 3, "model differs": 1, "disturbance above d": 1,
        "disturbance above d + model differs": 1}
    assert {k: v["cases"] for k, v in g["by_level"].items()} == {
        "0-0.5 d": 2, "0.5-1 d": 2, "1-1.25 d": 1, "> 1.25 d": 1}
    held = g["by_assumption"]["held"]
    assert held["with_violations"] == 2 and held["violation_rate"] == pytest.approx(2 / 3)
    assert held["peak_tip_deflection_rate_p50"] == pytest.approx(0.02)


@pytest.mark.slow
def test_c1_on_the_rig_as_it_is_rarely_leaves_x():
    """configs/campaigns/rig.toml (3 modes, +-10 % per mode, disturbances of every shape up to
    d): at least 90 % of the cases lie within the truth that hiwin-switching.toml declares (N28), and C1
    leaves X in under 10 % of all cases and 6 % of the held ones (measured 3.5 % on 10^4; the
    issue's goal, 0 held, is not reached: N28), ZVD in over 90 %."""
    from conftest import slow_scale

    spec = load_spec(CONFIG.parent / "campaigns" / "rig.toml")
    n = max(60, int(400 * slow_scale()))
    run = run_campaign(TEXT, str(CONFIG), spec, cases=n, seed=3, controllers=["c1", "zvd"],
                       progress=False)
    c1 = [r for r in run.rows if r["controller"] == "c1"]
    zvd = [r for r in run.rows if r["controller"] == "zvd"]
    assert len(c1) == len(zvd) == n
    held = [r for r in c1 if r["assumptions_held"]]
    assert len(held) >= 0.90 * n
    assert sum(r["violations"] > 0 for r in c1) < 0.10 * n
    assert sum(r["violations"] > 0 for r in held) < 0.06 * len(held)
    assert sum(r["violations"] > 0 for r in zvd) > 0.90 * n


@pytest.mark.slow
def test_the_default_config_never_leaves_x_on_the_held_rig_cases():
    """Issue 11, N44: configs/hiwin.toml (certified) on configs/campaigns/rig.toml: at least
    90 % of the cases held, 0 held cases outside X (the closing note has the 10^4-case run);
    ZVD on the same cases leaves X in most of them."""
    from conftest import slow_scale

    config = CONFIG.parent / "hiwin.toml"
    spec = load_spec(CONFIG.parent / "campaigns" / "rig.toml")
    n = max(60, int(400 * slow_scale()))
    run = run_campaign(config.read_text(), str(config), spec, cases=n, seed=3,
                       controllers=["c1", "zvd"], progress=False)
    c1 = [r for r in run.rows if r["controller"] == "c1"]
    zvd = [r for r in run.rows if r["controller"] == "zvd"]
    held = [r for r in c1 if r["assumptions_held"]]
    assert len(c1) == len(zvd) == n and len(held) >= 0.90 * n
    assert [r["case_id"] for r in held if r["violations"]] == []
    assert sum(r["violations"] > 0 for r in zvd) > 0.5 * n


@pytest.mark.slow
def test_c1_with_the_lqg_law_never_leaves_x_on_the_held_rig_cases():
    """N31: configs/hiwin-lqg.toml on configs/campaigns/rig.toml: 0 held cases outside X (the
    issue's goal; measured 0 of 9762 on 10^4), at least 90 % of the cases held."""
    from conftest import slow_scale

    config = CONFIG.parent / "hiwin-lqg.toml"
    spec = load_spec(CONFIG.parent / "campaigns" / "rig.toml")
    n = max(60, int(400 * slow_scale()))
    run = run_campaign(config.read_text(), str(config), spec, cases=n, seed=5,
                       controllers=["c1"], progress=False)
    held = [r for r in run.rows if r["assumptions_held"]]
    assert len(run.rows) == n and len(held) >= 0.90 * n
    assert sum(r["violations"] > 0 for r in held) == 0


@pytest.mark.slow
def test_the_certified_law_holds_x_on_the_cases_inside_its_certificate():
    """N36: configs/hiwin-certified.toml on configs/campaigns/rig-declared-sensors.toml (the
    rig with the declared sensors): every held case is inside the move certificate whole
    (sensors too), at least 90 % are held, and none leaves X; ZVD on the same cases does."""
    from conftest import slow_scale

    config = CONFIG.parent / "hiwin-certified.toml"
    spec = load_spec(CONFIG.parent / "campaigns" / "rig-declared-sensors.toml")
    n = max(60, int(400 * slow_scale()))
    run = run_campaign(config.read_text(), str(config), spec, cases=n, seed=7,
                       controllers=["c1", "zvd"], progress=False)
    c1 = [r for r in run.rows if r["controller"] == "c1"]
    held = [r for r in c1 if r["assumptions_held"]]
    assert len(c1) == n and len(held) >= 0.90 * n
    assert all(r["sensors_within"] for r in c1)
    assert sum(r["violations"] > 0 for r in held) == 0
    zvd = [r for r in run.rows if r["controller"] == "zvd"]
    assert sum(r["violations"] > 0 for r in zvd) > 0.5 * n


@pytest.mark.parametrize("server", ["silent", "http"])
def test_a_scheduler_that_is_not_dask_is_refused_within_a_bounded_wait(tmp_path, server):
    """Issue 12: a silent listener or an HTTP server on 127.0.0.1 once held the campaign
    forever; now it is an error naming the address within the connect timeout."""
    import http.server
    import threading

    if server == "silent":
        srv = socket.socket()
        srv.bind(("127.0.0.1", 0))
        srv.listen(5)
        port = srv.getsockname()[1]
        stop = srv.close
    else:
        class Quiet(http.server.SimpleHTTPRequestHandler):
            def log_message(self, *a):
                pass
        httpd = http.server.HTTPServer(("127.0.0.1", 0), Quiet)
        port = httpd.server_address[1]
        threading.Thread(target=httpd.serve_forever, daemon=True).start()
        stop = httpd.shutdown
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "flexbeam.cli", "campaign", str(CONFIG),
                            "--cases", "2", "--scheduler", f"tcp://127.0.0.1:{port}",
                            "--out", str(tmp_path / "c")], capture_output=True, text=True,
                           timeout=90)
        waited = time.monotonic() - t0
    finally:
        stop()
    assert r.returncode == 2 and f"tcp://127.0.0.1:{port}" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and waited < 60
    assert not (tmp_path / "c" / "campaign.json").exists()


def test_a_scheduler_killed_mid_run_keeps_the_rows_received(dask_cluster, tmp_path):
    """The scheduler dies while the campaign runs: a bounded wait, then a partial run with the
    rows received (never a traceback, never a hang)."""
    addr, workers = dask_cluster
    from flexbeam.campaign import run_campaign as run

    procs = []

    def kill(done, total):
        if done >= 4 and not procs:
            # the scheduler is the fixture's first process: find it by its port
            import psutil

            port = int(addr.rsplit(":", 1)[1])
            for p in psutil.process_iter(["cmdline"]):
                if p.info["cmdline"] and "scheduler" in " ".join(p.info["cmdline"]) \
                        and str(port) in p.info["cmdline"]:
                    p.kill()
                    procs.append(p.pid)
    t0 = time.monotonic()
    r = run(TEXT, str(CONFIG), SMALL, cases=200, seed=4, controllers=["c1"], progress=False,
            batch_size=1, scheduler=addr, on_progress=kill, silence=5.0)
    assert procs, "the scheduler was not killed"
    assert r.partial and r.partial.startswith("scheduler lost") and addr in r.partial
    assert 4 <= r.cases_done < 200 and time.monotonic() - t0 < 120
    keys = [(x["case_id"], x["controller"]) for x in r.rows]
    assert len(keys) == len(set(keys))


def test_campaign_with_an_explicit_law(tmp_path):
    """`campaign --law`: the workers run C1 from the law's bytes; the rows and the summary say
    how many periods it served; the table does not depend on the workers."""
    from flexbeam import load_config
    from flexbeam.outer.explicit import build_explicit_law
    from flexbeam.outer.setup import planner_for

    cfg = load_config(CONFIG)
    planner, _ = planner_for(cfg, sample_period=cfg.outer.period)
    law = build_explicit_law(planner, samples=30, trajectory_moves=4, seed=2, progress=False)
    data = law.save(tmp_path / "law.npz").read_bytes()
    kw = dict(cases=4, seed=3, controllers=["c1", "c3"], progress=False, law_bytes=data)
    one = run_campaign(TEXT, str(CONFIG), SMALL, workers=1, **kw)
    two = run_campaign(TEXT, str(CONFIG), SMALL, workers=2, batch_size=1, **kw)
    assert _table(one, tmp_path / "a.csv") == _table(two, tmp_path / "b.csv")
    c1 = [r for r in one.rows if r["controller"] == "c1"]
    assert all(r["explicit_served"] is not None and r["explicit_served"] >= 0 for r in c1)
    assert sum(r["explicit_served"] for r in c1) > 0
    assert all(r["explicit_served"] is None for r in one.rows if r["controller"] == "c3")
    from flexbeam.campaign import summarise

    s = summarise(one.rows, ["c1", "c3"], cases_per_second=1.0, results=tmp_path / "a.csv")
    assert s["controllers"]["c1"]["explicit_served"] == sum(r["explicit_served"] for r in c1)
