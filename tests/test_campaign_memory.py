"""Campaign memory: a worker does not grow with the cases, the parent holds the table once, the summary and report grow by a few bytes a case, the run reports its peaks."""

import gc
import json
import time
import tracemalloc
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from flexbeam.campaign import execute, run_campaign, spec_from_dict
from flexbeam.campaign.execute import IN_FLIGHT_PER_WORKER, _run_batch, _Table, peak_rss_bytes
from flexbeam.campaign import summary as summary_mod
from flexbeam.campaign.summary import (LEGEND_GRID, _columns, _scatter, legend_loc, place_legend,
                                       points_grid, summarise, write_report)
from flexbeam.cli import main

from test_campaign import cli_campaign_json
from test_campaign import dask_cluster  # noqa: F401  (the fixture: a local Dask cluster)

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hiwin-switching.toml"
TEXT = CONFIG.read_text()
SMALL = spec_from_dict({"duration": 0.6})


def _traced_after(first: int, cases: int, batch: int = 10) -> tuple[int, int]:
    """Run cases ``first..first+cases-1`` in this process as a worker does, dropping the
    rows; then the memory tracemalloc traces and the objects the collector tracks."""
    for a in range(first, first + cases, batch):
        _run_batch(TEXT, str(CONFIG), SMALL.as_dict(), 3, list(range(a, a + batch)), ["c1"])
    gc.collect()
    return tracemalloc.get_traced_memory()[0], len(gc.get_objects())


def test_a_worker_does_not_grow_with_the_cases():
    """After the bounded memos are full (64 entries each: state spaces, beam modes, ZOH),
    a worker's Python memory is the same after N and after 2N more cases. Anything kept
    per case would show: a row kept is 1.9 kB a case, a copy of the planner's state 1.0 kB
    and 1 object, a run's log about 1 MB (measured by adding each to ``case_rows``). The
    tolerance, 250 bytes a case and 20 objects in all, is what the bounded state holds more
    or less from one moment to the next: the memos' entries and the planner's hint of the
    last solve's active rows differ in size from case to case (34-48 bytes a case
    measured, 14 over 600 cases)."""
    tracemalloc.start()
    try:
        # warm-up: 100 cases, each a new truth, fill every memo (traced from the start, so
        # an entry replaced later is not counted as new)
        _traced_after(0, 100)
        m0, o0 = _traced_after(100, 60)
        m1, o1 = _traced_after(160, 60)
        m2, o2 = _traced_after(220, 60)
    finally:
        tracemalloc.stop()
    for lo, hi, dm, do in ((100, 160, m1 - m0, o1 - o0), (160, 220, m2 - m1, o2 - o1)):
        assert dm <= 250 * 60, f"cases {lo}..{hi}: {dm} bytes kept ({dm / 60:.0f} per case)"
        assert abs(do) <= 20, f"cases {lo}..{hi}: {do} more objects tracked"


def test_the_table_puts_each_row_in_place_and_counts_duplicates():
    t = _Table(3, ["c1", "zvd"])
    rows = [{"case_id": c, "controller": k} for c in (2, 0, 1) for k in ("zvd", "c1")]
    t.extend(rows[:4])
    assert [(r["case_id"], r["controller"]) for r in t.rows()] == [
        (0, "c1"), (0, "zvd"), (2, "c1"), (2, "zvd")]
    t.extend(rows[4:])
    assert t.rows() == [r for c in (0, 1, 2) for k in ("c1", "zvd") for r in rows
                        if (r["case_id"], r["controller"]) == (c, k)]
    t.extend([{"case_id": 1, "controller": "c1"}])
    assert (t.received, t.duplicates) == (7, 1)
    with pytest.raises(RuntimeError, match="case 3 outside the 3 cases"):
        t.extend([{"case_id": 3, "controller": "c1"}])


def _same(a: dict, b: dict) -> bool:
    """The same keys in the same order, each value of the same type and repr (so -0.0 is
    not 0.0, True is not 1, and NaN is NaN)."""
    return list(a) == list(b) and all(type(a[k]) is type(b[k]) and repr(a[k]) == repr(b[k])
                                      for k in a)


def test_the_table_gives_back_every_value_as_it_was_put_in():
    """The columns keep each value's type and bits: a column starts as floats, ints or
    bools by its first value that is not None, marks the Nones, and becomes a list of the
    values themselves at the first value of another type (an int in a float column, an
    int beyond int64, a string, a list). A row with other keys is kept whole. Read back by
    iterating, by index (negative too), by slice and by ``select``; a partial table gives
    its rows without the holes."""
    odd = [{"case_id": 0, "controller": "a", "x": None, "y": 1, "z": True, "s": "p"},
           {"case_id": 0, "controller": "b", "x": 1.5, "y": 2**70, "z": None, "s": "p"},
           {"case_id": 1, "controller": "a", "x": float("nan"), "y": -3, "z": False, "s": None},
           {"case_id": 2, "controller": "b", "x": -0.0, "y": 1.0, "z": "str", "s": "q"},
           {"case_id": 3, "controller": "a", "q": 1},
           {"case_id": 3, "controller": "b", "x": [1], "y": None, "z": True, "s": "p"},
           {"case_id": 4, "controller": "a", "x": 2.5, "y": 2**63 - 1, "z": 1, "s": "p"}]
    t = _Table(6, ["a", "b"])
    t.extend(odd[::-1])
    got = list(t.rows())
    assert len(got) == len(t.rows()) == 7 and all(_same(a, b) for a, b in zip(got, odd))
    assert _same(t.rows()[-1], odd[-1]) and _same(t.rows()[4], odd[4])
    assert all(_same(a, b) for a, b in zip(t.rows()[1:6:2], odd[1:6:2]))
    with pytest.raises(IndexError):
        t.rows()[7]
    sel = list(t.rows().select(("x", "s", "absent"), "a"))
    assert [r.get("x") for r in sel[:1]] == [None] and sel[2] == odd[4]   # whole: other keys
    assert [list(r) for r in sel] == [["x", "s"], ["x", "s"], ["case_id", "controller", "q"],
                                      ["x", "s"]]
    assert [r["s"] for r in t.rows().select(("s",), "b")] == ["p", "q", "p"]
    assert [len(r) for r in t.rows().select((), "b")] == [0, 0, 0]
    # floats, ints and bools only: arrays, 8 bytes a slot (1 for bools and masks)
    t = _Table(4, ["c1"])
    plain = [{"case_id": i, "controller": "c1", "f": i / 3, "n": i, "ok": i > 1,
              "t": None if i % 2 else 0.5} for i in range(4)]
    t.extend(plain)
    assert all(_same(a, b) for a, b in zip(t.rows(), plain))
    assert all(_same(t.rows()[i], plain[i]) for i in range(4))
    assert [type(c).__name__ for c in t._cols] == ["array", "list", "array", "array",
                                                   "array", "array"]
    assert t.nbytes == 4 * (8 + 8 + 8 + 8 + 1 + 8 + 1) + 4         # + the filled flags
    assert [r["t"] for r in t.rows()] == [0.5, None, 0.5, None]


def test_the_summary_and_the_report_of_the_table_are_those_of_its_rows(tmp_path):
    """The parent summarises and draws from its table (a pass makes each row with the keys
    it reads, :data:`~flexbeam.campaign.summary.READ_KEYS`): the summary is equal and every
    file of the report byte for byte the same as from the list of the same rows, with two
    controllers, an explicit law's counters on one of them and a controller with no rows."""
    rows = _synthetic_rows(900, ("c1", "zvd"))
    for i, r in enumerate(rows):
        r["explicit_served"] = i % 7 if r["controller"] == "zvd" else None
        r["explicit_fell_back"] = i % 2 if r["controller"] == "zvd" else None
    table = _Table(900, ["c1", "zvd", "c3"])
    table.extend(rows)
    files = ("summary.json", "campaign.html", "settling_histogram.png", "rate_vs_level.png",
             "deflection_vs_mismatch.png")
    made = {}
    for name, given in (("list", rows), ("table", table.rows())):
        s = summarise(given, ["c1", "zvd", "c3"], cases_per_second=1.0,
                      results=Path("results.csv"))
        write_report(given, s, ["c1", "zvd", "c3"], tmp_path)   # the same folder: the page names it
        assert s["controllers"]["zvd"]["explicit_served"] > 0
        made[name] = {f: (tmp_path / f).read_bytes() for f in files}
    for f in files:
        assert made["list"][f] == made["table"][f], f


def test_a_pool_holds_a_few_batches_per_worker_and_reports_their_memory(monkeypatch):
    """All batches submitted at once kept one future (and its rows) per batch for the whole
    run; now at most IN_FLIGHT_PER_WORKER per worker are submitted and not yet finished."""
    live = []

    class Counting(ProcessPoolExecutor):
        def submit(self, *a, **k):
            fut = super().submit(*a, **k)
            live.append(sum(not f.done() for f in submitted) + 1)
            submitted.append(fut)
            return fut

    submitted = []
    monkeypatch.setattr(execute, "ProcessPoolExecutor", Counting)
    run = run_campaign(TEXT, str(CONFIG), SMALL, cases=30, seed=3, controllers=["c1"],
                       workers=2, batch_size=1, progress=False)
    assert len(submitted) == 30 and max(live) <= IN_FLIGHT_PER_WORKER * 2
    assert [r["case_id"] for r in run.rows] == list(range(30))
    m = run.memory
    assert 1 <= m["workers_measured"] <= 2
    assert 0 < m["workers_peak_rss_bytes_max"] <= m["workers_peak_rss_bytes_sum"]
    assert m["workers_peak_rss_bytes_sum"] <= m["workers_measured"] * m["workers_peak_rss_bytes_max"]
    assert m["parent_peak_rss_bytes"] <= peak_rss_bytes()
    with open("/proc/self/status") as f:       # the peak is at least what is resident now
        now = next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmRSS"))
    assert peak_rss_bytes() >= now


#: A C1 row as a campaign makes one (its 36 keys: floats, ints, bools, strings, a None).
_ROW = {"controller": "c1", "case_id": 0, "seed": 1576890651, "shape": "adversarial",
        "level": 0.2368, "frequency": 20.23, "mismatch_1": 0.0164, "mismatch_2": -0.0812,
        "mismatch_3": -0.0134, "coulomb_friction": 2.395, "tip_mass_scale": 0.932,
        "sensor_resolution": 7.6e-07, "position_noise": 5.7e-08, "start": 0.156,
        "target": 0.207, "shape_used": "adversarial", "level_volts": 0.526,
        "disturbance_within_bound": True, "model_matches": True, "spillover_stable": True,
        "sensors_within": False, "assumptions_held": True, "settling_time": None,
        "peak_tip_deflection": 0.00196, "peak_tip_deflection_rate": 0.0447,
        "peak_base_velocity": 0.396, "max_abs_input": 4.458, "saturated_samples": 0,
        "steady_state_error": 0.000165, "iae": 0.00743, "violations_tip_deflection": 0,
        "violations_tip_deflection_rate": 0, "violations_base_position": 0,
        "violations_base_velocity": 0, "violations": 0, "peak_V_ratio": 98.5}


def _canned_batch(config_text, source, spec, seed, case_ids, controllers, law_bytes=None):
    """:func:`execute._measured_batch` without the simulation: a row per case and controller,
    each value new (as unpickled from a worker), and the worker's peak."""
    rows = [dict(_ROW, case_id=i, controller=c, seed=1000003 * i, level=0.1 + 1e-6 * i,
                 settling_time=None if i % 5 == 0 else 0.5 + 1e-6 * i)
            for i in case_ids for c in controllers]
    return rows, ("canned", execute.os.getpid(), peak_rss_bytes())


def _parent_beyond_the_table(monkeypatch, cases: int) -> int:
    """tracemalloc's memory held by the parent after a pool campaign of ``cases`` canned
    cases (2 workers, batches of 12, the rows kept), less the table's own buffers."""
    monkeypatch.setattr(execute, "_measured_batch", _canned_batch)
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        run = run_campaign(TEXT, str(CONFIG), SMALL, cases=cases, seed=3, controllers=["c1"],
                           workers=2, batch_size=12, progress=False)
        gc.collect()
        held = tracemalloc.get_traced_memory()[0] - base
    finally:
        tracemalloc.stop()
    assert len(run.rows) == cases and run.rows[-1]["case_id"] == cases - 1
    return held - run.memory.get("table_bytes", 0)   # none counted: the whole table


def test_the_parent_holds_nothing_per_case_beyond_the_table(monkeypatch):
    """A pool campaign's parent, on 1500 and on 6000 canned cases (the pool, the futures,
    the pickles and the table as in a run, without the simulation): what it holds beyond
    the table's buffers (``table_bytes``, 255 bytes a C1 case) does not grow with the
    cases. Allowed: 8 bytes a case, for the objects whose size varies from run to run (the
    last batches' results in flight when the snapshot is taken, the pool's queues).
    Measured: 1.5-1.9 bytes a case. With session 16's package (the table a list of the
    unpickled dicts, no buffers counted) it gives 1579 bytes a case; keeping each batch's
    result beside the columns gives 1605."""
    small, large = 1500, 6000
    _parent_beyond_the_table(monkeypatch, 100)      # the controller designed and cached
    beyond_small = _parent_beyond_the_table(monkeypatch, small)
    beyond_large = _parent_beyond_the_table(monkeypatch, large)
    per_case = (beyond_large - beyond_small) / (large - small)
    assert per_case <= 8, (f"beyond the table {beyond_small / 2**20:.2f} MiB at {small} "
                           f"cases, {beyond_large / 2**20:.2f} MiB at {large}: "
                           f"{per_case:.1f} bytes a case more")


def test_the_summary_and_the_report_give_the_peak_memory(tmp_path, capsys):
    printed, out = cli_campaign_json(tmp_path, capsys, 3)
    saved = json.loads((out / "summary.json").read_text())
    assert printed["memory"] == saved["memory"]
    m = saved["memory"]
    assert m["workers_measured"] == 0 and m["workers_peak_rss_bytes_max"] is None
    assert m["parent_peak_rss_bytes"] <= peak_rss_bytes()      # this process was the parent
    assert m["parent_peak_rss_bytes"] > 50 * 2**20             # numpy, scipy, the design
    page = (out / "campaign.html").read_text()
    assert f"parent {m['parent_peak_rss_bytes'] / 2**20:.0f} MiB (the cases ran in it)" in page
    assert main(["campaign", str(CONFIG), "--cases", "4", "--seed", "5", "--spec",
                 str(tmp_path / "spec.toml"), "--out", str(out), "--workers", "2",
                 "--batch-size", "1", "--force"]) == 0
    text = capsys.readouterr().out
    m = json.loads((out / "summary.json").read_text())["memory"]
    assert m["workers_measured"] >= 1 and "Peak resident memory: parent" in text
    assert f"sum of the workers {m['workers_peak_rss_bytes_sum'] / 2**20:.0f} MiB" in text


def test_the_plotted_columns_are_the_rows_values():
    rows = [{"settling_time": None if i % 3 == 0 else 0.1 * i, "level": 0.3 * i,
             "peak_tip_deflection_rate": 1e-3 * i, "assumptions_held": i % 2 == 0,
             "peak_tip_deflection": 2e-4 * i, "violations": i % 4,
             **({"mismatch_1": -0.01 * i} if i != 5 else {})} for i in range(9)]
    cols = _columns(rows)
    for key, v in cols.items():
        want = [np.nan if r.get(key, 0.0) is None else r.get(key, 0.0) for r in rows]
        np.testing.assert_array_equal(v, np.array(want, dtype=v.dtype), err_msg=key)
    assert cols["assumptions_held"].dtype == bool and cols["violations"].dtype.kind == "i"


def test_a_dask_cluster_does_not_keep_the_rows_received(dask_cluster):
    """Each batch's rows live on a Dask worker until the client drops the future: holding
    every future to the end kept a second copy of the table on the cluster. Now a future is
    dropped once its rows are in the table, so the scheduler holds only the results not yet
    received (40 - done) and those whose release is on its way: the tolerance, 3, is that
    lag; keeping them all would give the 30 received."""
    from distributed import Client

    addr, _ = dask_cluster
    seen = []
    with Client(addr, timeout="20s") as c:
        def in_memory(dask_scheduler):
            return sum(ts.state == "memory" for ts in dask_scheduler.tasks.values())

        def look(done, total):
            if done >= 30 and not seen:
                time.sleep(0.5)                     # let the releases reach the scheduler
                seen.append((done, c.run_on_scheduler(in_memory)))

        run = run_campaign(TEXT, str(CONFIG), SMALL, cases=40, seed=3, controllers=["c1"],
                           scheduler=addr, batch_size=1, progress=False, on_progress=look)
    assert seen, "the run never reported 30 cases done"
    done, held = seen[0]
    assert held - (40 - done) <= 3, f"{held} results on the cluster after {done} received"
    assert [r["case_id"] for r in run.rows] == list(range(40))
    assert run.memory["workers_measured"] == 2


def _synthetic_rows(cases: int, controllers=("c1",), seed: int = 7,
                    outside_every: int | None = None) -> list[dict]:
    """Rows with the keys the summary and the report read, about as a rig campaign's: one
    case in five never settles, a few break an assumption, and the cases with samples
    outside X are the first 40 (as in a campaign, few), and with ``outside_every`` also
    every such case (so most chunks of the deflection figure mix colours)."""
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(cases):
        for c in controllers:
            level = float(rng.uniform(0, 1.4))
            d_ok, m_ok = level <= 1.0, bool(rng.random() > 0.1)
            rows.append({"controller": c, "case_id": i, "seed": int(rng.integers(2**31)),
                         "level": level, "mismatch_1": float(rng.normal(0, 0.05)),
                         "disturbance_within_bound": d_ok, "model_matches": m_ok,
                         "spillover_stable": bool(rng.random() > 0.02),
                         "sensors_within": bool(rng.random() > 0.5),
                         "assumptions_held": d_ok and m_ok,
                         "settling_time": (None if rng.random() < 0.2
                                           else float(np.round(rng.uniform(0.2, 1.5), 4))),
                         "peak_tip_deflection": float(rng.uniform(1e-3, 4e-3)),
                         "peak_tip_deflection_rate": float(0.04 + 0.02 * level
                                                           + rng.normal(0, 0.005)),
                         "violations": (int(rng.integers(1, 9))
                                        if i < 40 or (outside_every and i % outside_every == 0)
                                        else 0)})
    return rows


def _step_peaks(rows, tmp_path, name) -> tuple[int, int]:
    """tracemalloc's peaks of summarise and of write_report of ``rows`` (held before), each
    above the memory traced before the step; the report's less four times the bytes of the
    page it wrote (see the test below)."""
    out = tmp_path / name
    out.mkdir()
    gc.collect()
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        summary = summarise(rows, ["c1"], cases_per_second=1.0, results=out / "results.csv")
        peak_summary = tracemalloc.get_traced_memory()[1] - base
        tracemalloc.reset_peak()
        write_report(rows, summary, ["c1"], out)
        peak_report = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    return peak_summary, peak_report - 4 * (out / "campaign.html").stat().st_size


def _table_of(rows, controllers=("c1",)):
    t = _Table(max(r["case_id"] for r in rows) + 1, list(controllers))
    t.extend(rows)
    return t.rows()


@pytest.mark.parametrize("outside_every", [None, 50])
def test_the_summary_and_the_report_do_not_grow_with_the_cases(tmp_path, monkeypatch,
                                                               outside_every):
    """tracemalloc's peak of summarise and of write_report beyond the rows (a campaign's
    table), on N = 3000 and 4N = 12000 cases, with chunks of 512 points and values
    (:data:`~flexbeam.campaign.summary.SCATTER_CHUNK`, ``SELECT_HOLD``; 256 bins a counting
    pass), so what a chunk needs is the same at both sizes. Each step may grow by 3 bytes a
    case: the heap's noise is about 0.5 (a pass over one controller's rows of the table
    made a mask of its slots, 0.9 bytes a case, until the merge of session 18 took them by
    ``islice``: the summary 1.44 -> 0.45 bytes a case, the report 0.87 -> 0.78).
    The page holds the three PNGs in base64 in up to four copies while it is written (the
    images, the body, the page, its encoding); how well the points compress, not how many
    there are, sets its size (290-340 KiB here, smaller at 4N), so four times its bytes are
    taken off the report's peak. Measured: 1.3-1.7 bytes a case for the summary and
    0.4-1.3 for the report. Session 17's package (each chunk's collection kept until the
    figure was written, the histogram's column, a float column of each group in the
    summary) gives 7.0-7.3 and 60-131; with 40 cases outside X only, or one in 50 (chunks
    of mixed colours, which kept a colour a point). With only the settling times'
    percentiles taken from a column of them again, the summary gives 8.9."""
    monkeypatch.setattr(summary_mod, "SCATTER_CHUNK", 512)
    monkeypatch.setattr(summary_mod, "SELECT_HOLD", 512)
    monkeypatch.setattr(summary_mod, "SELECT_BINS", 256)
    _step_peaks(_table_of(_synthetic_rows(300)), tmp_path, "warm")   # fonts and caches
    small, large = 3000, 12000
    peaks = {n: _step_peaks(_table_of(_synthetic_rows(n, outside_every=outside_every)),
                            tmp_path, str(n)) for n in (small, large)}
    for i, step in enumerate(("summarise", "write_report")):
        per_case = (peaks[large][i] - peaks[small][i]) / (large - small)
        assert per_case <= 3, (f"{step}: peak {peaks[small][i] / 2**20:.2f} MiB at {small} "
                               f"cases, {peaks[large][i] / 2**20:.2f} MiB at {large}: "
                               f"{per_case:.1f} bytes a case more")


@pytest.mark.parametrize("hold", [None, 16])
def test_the_summary_by_passes_is_the_summary_of_lists(monkeypatch, hold):
    """The figures made by passes over the rows (session 16) against the same figures made
    from lists and copies as before, on rows with ties, cases that never settled, an
    explicit law's counters and a controller with no rows: equal, to the last bit; with
    the percentiles' passes as shipped (a counting pass, then the values: session 18) and
    with 16 values held and 4 bins a pass (many counting passes, ranges of one key)."""
    if hold:
        monkeypatch.setattr(summary_mod, "SELECT_HOLD", hold)
        monkeypatch.setattr(summary_mod, "SELECT_BINS", 4)
    rows = _synthetic_rows(700, ("c1", "zvd"))
    for i, r in enumerate(rows):
        if r["controller"] == "zvd":
            r.update(explicit_served=i % 7, explicit_fell_back=i % 2,
                     peak_tip_deflection_rate=round(r["peak_tip_deflection_rate"], 3))

    def group(g):
        rate = np.array([r["peak_tip_deflection_rate"] for r in g])
        viol = sum(r["violations"] > 0 for r in g)
        return {"cases": len(g), "with_violations": viol, "violation_rate": viol / len(g),
                "peak_tip_deflection_rate_p50": float(np.median(rate)),
                "peak_tip_deflection_rate_p90": float(np.percentile(rate, 90)),
                "peak_tip_deflection_p90": float(np.percentile(
                    [r["peak_tip_deflection"] for r in g], 90))}

    got = summarise(rows, ["c1", "zvd", "c3"], cases_per_second=2.0, results=Path("r.csv"))
    assert got["controllers"]["c3"]["cases"] == 0 and got["controllers"]["c3"]["worst_cases"] == []
    for c in ("c1", "zvd"):
        mine = [r for r in rows if r["controller"] == c]
        s = got["controllers"][c]
        settle = np.array([r["settling_time"] for r in mine if r["settling_time"] is not None])
        assert s["settling_time"] == {"max": float(settle.max()), **{
            f"p{q}": float(np.percentile(settle, q)) for q in (50, 90, 99)}}
        held = [r for r in mine if r["assumptions_held"]]
        assert s["assumptions_held"] == len(held)
        assert s["cases_with_violations_when_held"] == sum(r["violations"] > 0 for r in held)
        assert s["never_settled"] == sum(r["settling_time"] is None for r in mine)
        worst = sorted(mine, key=lambda r: (r["violations"], r["peak_tip_deflection_rate"]),
                       reverse=True)[:summary_mod.WORST_CASES]
        assert [w["case_id"] for w in s["worst_cases"]] == [r["case_id"] for r in worst]
        deg = s["degradation"]
        reasons = {}
        for r in mine:
            reasons.setdefault(summary_mod._reason(r), []).append(r)
        assert deg["by_assumption"] == {k: group(v) for k, v in sorted(reasons.items())}
        assert deg["by_level"]["0-0.5 d"] == group([r for r in mine if r["level"] <= 0.5])
        assert deg["by_level"]["> 1.25 d"] == group([r for r in mine if r["level"] > 1.25])
    assert got["controllers"]["zvd"]["explicit_served"] == sum(
        i % 7 for i, r in enumerate(rows) if r["controller"] == "zvd")
    assert "explicit_served" not in got["controllers"]["c1"]


def _pixels(draw) -> np.ndarray:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(3, 2))
    draw(ax)
    fig.canvas.draw()
    px = np.asarray(fig.canvas.buffer_rgba()).copy()
    plt.close(fig)
    return px


@pytest.mark.parametrize("violations", ["mixed", "none", "one point"])
def test_a_scatter_in_chunks_has_the_pixels_of_one_scatter(monkeypatch, violations):
    """Chunks of 7 points, made from the rows, against one ax.scatter of every point with a
    colour per point: the same pixels, whether the chunks mix colours (a colour per point),
    have one colour (two equal rows) or there is one point (matplotlib's single path)."""
    from matplotlib.colors import to_rgba

    monkeypatch.setattr(summary_mod, "SCATTER_CHUNK", 7)
    n = 1 if violations == "one point" else 60
    rows = _synthetic_rows(n)
    for i, r in enumerate(rows):
        r["violations"] = int(violations == "mixed" and i % 5 == 0)
    red, green = np.array(to_rgba("tab:red")), np.array(to_rgba("tab:green"))
    k = _columns(rows)

    def one(ax):
        ax.scatter(np.abs(k["mismatch_1"]), k["peak_tip_deflection"] * 1e3, s=30, alpha=0.6,
                   c=np.where((k["violations"] > 0)[:, None], red, green))

    def chunked(ax):
        pc = _scatter(ax, rows, len(rows), ("mismatch_1", np.abs),
                      ("peak_tip_deflection", lambda v: v * 1e3), s=30, alpha=0.6,
                      color=(red, green), flag="violations")
        # one collection left, drawing the chunks in turn; no offsets held between draws
        assert list(ax.collections) == [pc] and len(pc.get_offsets()) == 0
        assert len(list(pc._flexbeam_chunks)) == -(-n // 7)

    np.testing.assert_array_equal(_pixels(chunked), _pixels(one))

    # a matplotlib whose collections lack the private attributes the chunked draw restores:
    # every chunk's collection is kept, as before session 18, with the same pixels
    monkeypatch.setattr(summary_mod, "_CHUNKED_ATTRS", ("_no_such_attribute",))

    def kept(ax):
        pc = _scatter(ax, rows, len(rows), ("mismatch_1", np.abs),
                      ("peak_tip_deflection", lambda v: v * 1e3), s=30, alpha=0.6,
                      color=(red, green), flag="violations")
        assert len(ax.collections) == -(-n // 7) and not hasattr(pc, "_flexbeam_chunks")

    np.testing.assert_array_equal(_pixels(kept), _pixels(one))


def test_the_legend_goes_where_the_points_are_not():
    """Points in one corner: the legend goes to the first standard place, in loc="best"'s
    order, that covers none of them (by the grid's cells, so truly none); a line across
    that place sends it on to the next; points everywhere but the lower left send it there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(1)
    fig, ax = plt.subplots(figsize=(4, 3))
    x, y = rng.uniform(0.6, 1.0, 3000), rng.uniform(0.55, 1.0, 3000)  # the upper right
    ax.scatter(x, y, s=4, label="points")
    ax.set_xlim(0, 1), ax.set_ylim(0, 1)
    counts = points_grid(ax)
    assert counts.shape == (LEGEND_GRID, LEGEND_GRID) and counts.sum() == 3000
    assert counts[: LEGEND_GRID // 2].sum() == 0 and counts[:, : LEGEND_GRID // 2].sum() == 0
    leg = place_legend(ax)
    assert leg._loc == 2                                  # "upper left"
    fig.canvas.draw()
    box = leg.get_window_extent()
    inside = box.count_contains(ax.transData.transform(np.column_stack([x, y])))
    assert inside == 0
    # a line through the upper left's place: the next place without points, "lower left"
    assert place_legend(ax, hlines=(0.92,))._loc == 3
    plt.close(fig)

    grid = np.ones((10, 10), int)
    grid[:3, :3] = 0
    assert legend_loc(grid, (0.2, 0.2), (0.02, 0.02)) == "lower left"
    assert legend_loc(np.zeros((10, 10), int), (0.2, 0.2), (0.02, 0.02)) == "upper right"
    full = np.ones((10, 10), int)
    full[4:6, 4:6] = 0                       # the fewest covered, at the centre
    assert legend_loc(full, (0.1, 0.1), (0.02, 0.02)) == "center"


def _plain_scatter(ax, rows, count, x, y, *, color, flag=None, label=None, **kw):
    """matplotlib's own drawing of :func:`_scatter`'s points: one ``ax.scatter`` of every
    point, with a colour a point where there is a ``flag``."""
    keys = (x[0], y[0]) + ((flag,) if flag else ())
    k = _columns(summary_mod._only(rows, keys), keys, count)
    xs, ys = (k[key] if f is None else f(k[key]) for key, f in (x, y))
    c = color if not flag else np.where((k[flag] > 0)[:, None], color[0], color[1])
    return ax.scatter(xs, ys, c=c, label=label, **kw)


def _plain_hist(ax, rows, key, bins, **kw):
    """``ax.hist`` of the whole column, as the report drew it before session 18."""
    column = np.array([r[key] for r in summary_mod._only(rows, (key,))], float)
    return ax.hist(column, bins=bins, **kw) if len(column) else None


@pytest.mark.parametrize("cases, controllers, outside_every",
                         [(700, ("c1", "zvd"), 9), (400, ("c1",), None), (1, ("c1",), None)])
def test_the_report_draws_the_pixels_of_one_collection(tmp_path, monkeypatch, cases,
                                                       controllers, outside_every):
    """The report's PNGs, each scatter drawn a chunk at a time (chunks of 7 points, so
    100 a scatter) by one collection and the histogram counted a chunk at a time, against
    the same report drawn by matplotlib from whole columns (one ``ax.scatter`` of every
    point, ``ax.hist`` of the settling times): the same image size
    (``bbox_inches="tight"``) and the same RGBA pixels, with two controllers (the legend
    on the first axes, chunks of mixed colours and of one), one, and a single case. The
    summary made by passes is the same too."""
    import matplotlib.image as mpimg

    rows = _synthetic_rows(cases, controllers, outside_every=outside_every)
    monkeypatch.setattr(summary_mod, "SCATTER_CHUNK", 7)
    made = {}
    for how in ("chunks", "plain"):
        if how == "plain":
            monkeypatch.setattr(summary_mod, "_scatter", _plain_scatter)
            monkeypatch.setattr(summary_mod, "_hist", _plain_hist)
        out = tmp_path / how
        out.mkdir()
        table = _table_of(rows, controllers)
        s = summarise(table, list(controllers), cases_per_second=1.0,
                      results=Path("results.csv"))
        write_report(table, s, list(controllers), out)
        made[how] = out
    for name in ("settling_histogram", "rate_vs_level", "deflection_vs_mismatch"):
        a, b = (mpimg.imread(made[h] / f"{name}.png") for h in ("chunks", "plain"))
        assert a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert ((made["chunks"] / "summary.json").read_bytes()
            == (made["plain"] / "summary.json").read_bytes())


def test_the_histogram_by_chunks_has_the_bars_of_ax_hist(monkeypatch):
    """:func:`~flexbeam.campaign.summary._hist` (a range pass and a counting pass, chunks
    of 7) against ``ax.hist(column, bins=40)``: the same rectangles, to the last bit, for
    spread values with ties, one value repeated (matplotlib's range of +-0.5) and a single
    value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setattr(summary_mod, "SCATTER_CHUNK", 7)
    rng = np.random.default_rng(3)
    for values in (np.round(rng.uniform(0.2, 1.5, 500), 3), np.full(30, 0.7), [1.25]):
        rows = [{"settling_time": float(v)} for v in values]
        bars = []
        for draw in (lambda ax: summary_mod._hist(ax, rows, "settling_time", bins=40),
                     lambda ax: ax.hist(np.array(values, float), bins=40)):
            fig, ax = plt.subplots()
            _, edges, patches = draw(ax)
            bars.append([(p.get_x(), p.get_y(), p.get_width(), p.get_height())
                         for p in patches])
            plt.close(fig)
        assert len(bars[0]) == 40 and bars[0] == bars[1]
    fig, ax = plt.subplots()
    assert summary_mod._hist(ax, [], "settling_time", bins=40) is None
    plt.close(fig)


def _columns_for_percentiles():
    rng = np.random.default_rng(11)
    yield "uniform", rng.uniform(0.2, 1.5, 5000)
    yield "ties", np.round(rng.uniform(0.0, 1.0, 3001), 2)          # 101 values
    yield "one value", np.full(700, 0.125)
    yield "signs and zeros", np.concatenate([rng.normal(0, 1, 900), [0.0, -0.0] * 50])
    yield "outliers", np.concatenate([rng.uniform(0.04, 0.08, 2000), [1e300, -1e-300,
                                                                      5e-324]])
    for n in (1, 2, 3, 4, 17, 100, 101):
        yield f"n = {n}", rng.uniform(0, 1, n)


@pytest.mark.parametrize("hold, bins", [(None, None), (16, 4), (1, 2)])
def test_the_percentiles_by_passes_are_numpys(monkeypatch, hold, bins):
    """:func:`~flexbeam.campaign.summary._quantiles` against ``np.percentile`` and
    ``np.median`` of the whole column, to the last bit (``repr``, so -0.0 is not 0.0 and
    NaN is NaN), for the percentiles the summary reports and 0 and 100: spread values,
    ties, one value, signs and zeros, outliers and a few small counts; with the shipped
    passes and with few values held and few bins (many counting passes, ranges of one
    key). Each counting pass divides the range of keys by the bins, so the passes are at
    most ceil(64 / log2(bins)) + 1. A NaN makes every figure NaN, as numpy gives."""
    if hold:
        monkeypatch.setattr(summary_mod, "SELECT_HOLD", hold)
        monkeypatch.setattr(summary_mod, "SELECT_BINS", bins)
    qs = ("median", 50, 90, 99, 0, 100)
    for name, values in _columns_for_percentiles():
        passes = []

        def chunks():
            passes.append(1)
            return ({"v": values[a:a + 7]} for a in range(0, len(values), 7))

        got = summary_mod._quantiles(chunks, len(values), {"v": qs},
                                     {"v": (float(values.min()), float(values.max()))})["v"]
        want = [float(np.median(values)) if q == "median" else float(np.percentile(values, q))
                for q in qs]
        assert [repr(g) for g in got] == [repr(w) for w in want], name
        b = summary_mod.SELECT_BINS
        assert len(passes) <= -(-64 // int(np.log2(b))) + 1, (name, len(passes))
    nan = np.array([0.5, np.nan, 0.25])
    got = summary_mod._quantiles(lambda: iter([{"v": nan}]), 3, {"v": (90,)},
                                 {"v": (float("nan"), float("nan"))})["v"]
    assert np.isnan(got[0]) and np.isnan(np.percentile(nan, 90))
