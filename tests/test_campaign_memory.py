"""Campaign memory: a worker does not grow with the cases, the parent holds the table once, the run reports its peaks."""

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
from flexbeam.campaign.summary import _columns
from flexbeam.cli import main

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
    assert all(a is b for a, b in zip(sorted(rows, key=lambda r: (r["case_id"],
                                      r["controller"])), t.rows()))   # the same objects
    t.extend([{"case_id": 1, "controller": "c1"}])
    assert (t.received, t.duplicates) == (7, 1)
    with pytest.raises(RuntimeError, match="case 3 outside the 3 cases"):
        t.extend([{"case_id": 3, "controller": "c1"}])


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


def test_the_summary_and_the_report_give_the_peak_memory(tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text("[campaign]\nduration = 0.6\n")
    out = tmp_path / "camp"
    assert main(["campaign", str(CONFIG), "--cases", "3", "--seed", "5", "--spec", str(spec),
                 "--out", str(out), "--workers", "1", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    saved = json.loads((out / "summary.json").read_text())
    assert printed["memory"] == saved["memory"]
    m = saved["memory"]
    assert m["workers_measured"] == 0 and m["workers_peak_rss_bytes_max"] is None
    assert m["parent_peak_rss_bytes"] <= peak_rss_bytes()      # this process was the parent
    assert m["parent_peak_rss_bytes"] > 50 * 2**20             # numpy, scipy, the design
    page = (out / "campaign.html").read_text()
    assert f"parent {m['parent_peak_rss_bytes'] / 2**20:.0f} MiB (the cases ran in it)" in page
    assert main(["campaign", str(CONFIG), "--cases", "4", "--seed", "5", "--spec", str(spec),
                 "--out", str(out), "--workers", "2", "--batch-size", "1", "--force"]) == 0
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
