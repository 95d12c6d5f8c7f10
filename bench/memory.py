"""Memory of a campaign (issue 16): the peak resident memory of the parent and its workers at several sizes.

    python bench/memory.py [--sizes 1000,10000,100000] [--max-cases N] [--interval 0.25]
                           [--config FILE] [--out DIR] [--keep] [--no-steps]

Runs ``flexbeam campaign configs/hiwin.toml --spec configs/campaigns/rig.toml --controllers c1
--seed 3 --workers 2`` once per size (sizes above ``--max-cases`` are skipped), and samples
the process tree of that command every ``--interval`` seconds from ``/proc``: ``VmRSS`` and
``VmHWM`` (the kernel's own peak) of ``/proc/PID/status`` and ``Pss`` of
``/proc/PID/smaps_rollup`` for the parent and every descendant. The forked workers share the
parent's pages copy-on-write, so the sum of their RSS counts those pages once per process;
the sum of PSS counts each page once (shared pages split between the processes).

One row per size: wall time, peak RSS of the parent (its ``VmHWM``), of the largest worker,
of the sum over the tree (the largest sum seen in one sample), of the sum of PSS, the
results table's own size, and the campaign's own report of its memory (``summary.json``,
``memory``, with the bytes of the table's buffers where the package counts them). The
table's size is measured, not assumed, at each size: in a fresh process the installed
package's table (``execute._Table``) takes as many C1 rows as the run has (the rows of 96
cases run first, repeated with their case ids set), pickled in batches of 12 and unpickled
one batch at a time as the pool's results are; its ``RssAnon`` after less before is the
table (allocator overhead included), and tracemalloc's count on a second copy is printed.
The last lines give the growth per 1000 cases between consecutive sizes: of the parent, of
the parent less the table (what grows beyond the table), and of the largest worker.

Then the summary and report step alone, on each run's own rows: a fresh process reads the
run's ``results.csv`` (:func:`~flexbeam.campaign.summary.read_table`), puts the rows into the
package's table as the parent holds them (``execute._Table``; its rows are what the step
reads), draws one small report to warm matplotlib up, and measures ``summarise`` and ``write_report`` once with
:mod:`tracemalloc` (the peak of Python's allocations, numpy's included) and once by
``VmHWM`` (reset through ``/proc/self/clear_refs``) above the ``VmRSS`` before: what the
step needs beyond the rows, and its growth per 1000 cases.

Linux only (``/proc``). The machine is shared: ``uptime`` is printed before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "hiwin.toml"
SPEC = ROOT / "configs" / "campaigns" / "rig.toml"
MB = 1024 * 1024


def _status(pid: int) -> dict | None:
    """``VmRSS``, ``VmHWM`` (bytes) and ``PPid`` of a process, None once it is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    out = {}
    for line in text.splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(val.split()[0]) * 1024
        elif key == "PPid":
            out[key] = int(val)
    return out if "VmRSS" in out else None


def _pss(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) * 1024
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        pass
    return 0


def _tree(root: int) -> list[int]:
    """``root`` and its descendants (from the ``PPid`` of every process)."""
    parent = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                stat = Path(f"/proc/{name}/stat").read_text()
            except (FileNotFoundError, ProcessLookupError, PermissionError):
                continue
            # the command name is in parentheses and may hold spaces
            parent[int(name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, frontier = [root], [root]
    while frontier:
        frontier = [p for p, pp in parent.items() if pp in frontier]
        tree.extend(frontier)
    return tree


def sample_run(cmd: list[str], interval: float) -> dict:
    """Run ``cmd`` and sample its process tree until it ends: the peaks seen."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hwm: dict[int, int] = {}              # pid -> largest VmHWM (or VmRSS) seen
    peak_sum = peak_pss = 0
    samples = 0
    while proc.poll() is None:
        rss_sum = pss_sum = 0
        for pid in _tree(proc.pid):
            st = _status(pid)
            if st is None:
                continue
            hwm[pid] = max(hwm.get(pid, 0), st.get("VmHWM", 0), st["VmRSS"])
            rss_sum += st["VmRSS"]
            pss_sum += _pss(pid)
        peak_sum, peak_pss = max(peak_sum, rss_sum), max(peak_pss, pss_sum)
        samples += 1
        time.sleep(interval)
    out, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}\n{err[-2000:]}")
    workers = {p: v for p, v in hwm.items() if p != proc.pid}
    return {"wall": wall, "parent": hwm.get(proc.pid, 0),
            "worker": max(workers.values(), default=0), "workers": len(workers),
            "sum": peak_sum, "pss": peak_pss, "samples": samples, "stdout": out}


def _rss() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def _c1_rows(cases: int = 96, batch: int = 12) -> list[dict]:
    """The rows of ``cases`` C1 cases of the bench's campaign, run here in batches of
    ``batch`` (about a campaign's batch of 0.5 s)."""
    from flexbeam.campaign.execute import run_batch
    from flexbeam.campaign.spec import load_spec

    spec = load_spec(str(SPEC)).as_dict()
    text = CONFIG.read_text()
    return [r for a in range(0, cases, batch)
            for r in run_batch(text, str(CONFIG), spec, 3, list(range(a, a + batch)), ["c1"])]


def _canned_batches(rows: list[dict], cases: int, batch: int = 12):
    """Pickled batches of ``rows`` for case ids ``0..cases-1``, as they reach the parent from
    a pool (rows and the worker's ``(host, pid, peak)``): the values of case ``i`` are those
    of ``rows[i % len(rows)]`` with its ``case_id`` set. Each batch is pickled when asked for."""
    for a in range(0, cases, batch):
        yield pickle.dumps(([dict(rows[i % len(rows)], case_id=i)
                             for i in range(a, min(a + batch, cases))],
                            ("bench", 0, 0)))


def table_bytes(cases: int, rows_file: str | None = None) -> dict:
    """The memory of a ``cases``-case C1 table in the parent, measured on its own in this
    process: :class:`~flexbeam.campaign.execute._Table` (the installed package's) takes the
    pickled batches of :func:`_canned_batches` one by one, unpickled as the pool's results
    are. ``rss``: ``RssAnon`` after less before (allocator overhead included); ``traced``:
    :mod:`tracemalloc`'s current memory after less before, on a second table; ``own``: the
    table's own count of its buffers (``nbytes``), where the package has one. Bytes."""
    import gc

    from flexbeam.campaign.execute import _Table

    # rows run in another process (``rows_file``, a pickle of :func:`_c1_rows`): running them
    # here would leave the controller's design freed in the heap, and the table would take
    # that memory without adding to the resident set
    rows = pickle.loads(Path(rows_file).read_bytes()) if rows_file else _c1_rows()

    def build():
        t = _Table(cases, ["c1"])
        for blob in _canned_batches(rows, cases):
            t.add(pickle.loads(blob))
        return t

    gc.collect()
    before = _status_bytes("RssAnon")
    held = build()
    gc.collect()
    rss = _status_bytes("RssAnon") - before
    del held
    gc.collect()
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    again = build()
    gc.collect()
    traced = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    return {"rss": rss, "traced": traced, "own": getattr(again, "nbytes", None)}


def _hwm_reset() -> None:
    with open("/proc/self/clear_refs", "w") as f:       # 5: reset VmHWM to VmRSS
        f.write("5")


def _status_bytes(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no {key} in /proc/self/status")


def measure_steps(results: str) -> dict:
    """In this process: the memory ``summarise`` and ``write_report`` need beyond the rows
    of ``results`` (a campaign's ``results.csv``), by tracemalloc's peak and by ``VmHWM``
    above ``VmRSS``, each step once with each (bytes), and their CPU times (s)."""
    import gc

    from flexbeam.campaign.summary import read_table, summarise, write_report

    from flexbeam.campaign.execute import _Table

    rows = read_table(Path(results))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    # the rows as the parent holds them (the installed package's table)
    table = _Table(max(r["case_id"] for r in rows) + 1, controllers)
    table.extend(rows)
    del rows
    rows = table.rows()
    work = Path(tempfile.mkdtemp(prefix="flexbeam-memory-steps-"))
    warm = rows[:300]
    write_report(warm, summarise(warm, controllers, cases_per_second=1.0,
                                 results=work / "r.csv"), controllers, work)
    out = {"rows": len(rows)}
    for how in ("traced", "hwm"):
        gc.collect()
        if how == "traced":
            tracemalloc.start()
            base = tracemalloc.get_traced_memory()[0]
        else:
            _hwm_reset()
            base = _status_bytes("VmRSS")
        peaks, cpu = [], []
        for step in ("summarise", "write_report"):
            if how == "traced":
                tracemalloc.reset_peak()
            t = time.process_time()
            if step == "summarise":
                summary = summarise(rows, controllers, cases_per_second=1.0,
                                    results=work / "results.csv")
            else:
                write_report(rows, summary, controllers, work)
            cpu.append(time.process_time() - t)
            peaks.append((tracemalloc.get_traced_memory()[1] if how == "traced"
                          else _status_bytes("VmHWM")) - base)
        if how == "traced":
            tracemalloc.stop()
        out[how] = dict(zip(("summarise", "write_report"), peaks))
        out[f"{how}_cpu"] = dict(zip(("summarise", "write_report"), cpu))
    import shutil

    shutil.rmtree(work, ignore_errors=True)
    return out


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000,100000",
                    help="comma-separated case counts (default 1000,10000,100000)")
    ap.add_argument("--max-cases", type=int, default=None,
                    help="skip the sizes above this")
    ap.add_argument("--interval", type=float, default=0.25, help="seconds between samples")
    ap.add_argument("--config", default=str(CONFIG))
    ap.add_argument("--out", default=None, help="folder for the runs (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the runs' folders")
    ap.add_argument("--no-steps", action="store_true",
                    help="do not measure the summary and report step on each run's rows")
    ap.add_argument("--measure-steps", metavar="RESULTS_CSV", help=argparse.SUPPRESS)
    ap.add_argument("--measure-table", metavar="CASES", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--rows", metavar="PICKLE", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.measure_steps:                    # the child of the step measurement
        print(json.dumps(measure_steps(args.measure_steps)))
        return 0
    if args.measure_table:                    # the child of the table measurement
        print(json.dumps(table_bytes(args.measure_table, args.rows)))
        return 0
    sizes = [int(s) for s in args.sizes.split(",")]
    if any(s < 1 for s in sizes):
        raise SystemExit(f"--sizes = {args.sizes!r}: every size must be >= 1")
    if args.max_cases is not None:
        sizes = [s for s in sizes if s <= args.max_cases]
    if not sizes:
        raise SystemExit(f"--max-cases = {args.max_cases}: no size left of {args.sizes!r}")
    exe = Path(sys.executable).parent / "flexbeam"
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="flexbeam-memory-"))
    print(f"before: {_uptime()}")
    tables = {}
    print("The table alone, per size (a fresh process; C1 rows unpickled in batches of 12 into "
          "the package's table; bytes a row)")
    rows_file = base / "c1-rows.pickle"
    base.mkdir(parents=True, exist_ok=True)
    rows_file.write_bytes(pickle.dumps(_c1_rows()))
    for n in sizes:
        child = subprocess.run([sys.executable, __file__, "--measure-table", str(n),
                                "--rows", str(rows_file)], capture_output=True, text=True)
        if child.returncode != 0:
            raise RuntimeError(f"table measurement: exit {child.returncode}\n"
                               f"{child.stderr[-2000:]}")
        t = tables[n] = json.loads(child.stdout.splitlines()[-1])
        own = f", own count {t['own'] / n:.1f}" if t["own"] is not None else ""
        print(f"  {n} cases: resident {t['rss'] / n:.1f}, traced {t['traced'] / n:.1f}{own}",
              flush=True)
    rows = []
    for n in sizes:
        out = base / f"campaign-{n}"
        cmd = [str(exe), "campaign", args.config, "--spec", str(SPEC), "--controllers", "c1",
               "--seed", "3", "--workers", "2", "--cases", str(n), "--force", "--out", str(out)]
        started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        r = sample_run(cmd, args.interval)
        summary = json.loads((out / "summary.json").read_text())
        r.update(n=n, table=tables[n]["rss"], started=started, own=summary.get("memory"))
        rows.append(r)
        print(f"  {n} cases: started {started}, {r['wall']:.1f} s, {r['samples']} samples, "
              f"{r['workers']} workers; {_uptime()}", flush=True)
    head = ("cases", "wall (s)", "cases/s", "parent MB", "worker MB", "sum RSS MB",
            "sum PSS MB", "table MB", "parent-table MB", "own: parent", "own: workers",
            "own: table")
    print("\nPeak resident memory (MB = MiB = 2^20 bytes); 'own' = the campaign's summary.json")
    print("".join(f"{h:>16}" for h in head))
    for r in rows:
        own = r["own"] or {}
        vals = (r["n"], f"{r['wall']:.1f}", f"{r['n'] / r['wall']:.1f}",
                f"{r['parent'] / MB:.1f}", f"{r['worker'] / MB:.1f}", f"{r['sum'] / MB:.1f}",
                f"{r['pss'] / MB:.1f}", f"{r['table'] / MB:.1f}",
                f"{(r['parent'] - r['table']) / MB:.1f}",
                f"{own['parent_peak_rss_bytes'] / MB:.1f}" if own else "-",
                f"{own['workers_peak_rss_bytes_max'] / MB:.1f}" if own else "-",
                f"{own['table_bytes'] / MB:.1f}" if own.get("table_bytes") else "-")
        print("".join(f"{v:>16}" for v in vals))
    for a, b in zip(rows, rows[1:]):
        k = (b["n"] - a["n"]) / 1000
        print(f"growth per 1000 cases, {a['n']} -> {b['n']}: parent "
              f"{(b['parent'] - a['parent']) / MB / k:.3f} MB, parent beyond the table "
              f"{(b['parent'] - b['table'] - a['parent'] + a['table']) / MB / k:.3f} MB, "
              f"largest worker {(b['worker'] - a['worker']) / MB / k:.3f} MB")
    if not args.no_steps:
        print("\nThe summary and report step on each run's rows, in a fresh process (MB = MiB; "
              "'traced' = tracemalloc's peak, 'HWM' = VmHWM above VmRSS before; each step "
              "beyond the rows)")
        head = ("cases", "summarise traced", "report traced", "summarise HWM", "report HWM",
                "CPU s")
        print("".join(f"{h:>18}" for h in head))
        for r in rows:
            child = subprocess.run([sys.executable, __file__, "--measure-steps",
                                    str(base / f"campaign-{r['n']}" / "results.csv")],
                                   capture_output=True, text=True)
            if child.returncode != 0:
                raise RuntimeError(f"step measurement: exit {child.returncode}\n"
                                   f"{child.stderr[-2000:]}")
            st = r["steps"] = json.loads(child.stdout.splitlines()[-1])
            vals = (r["n"], *(f"{st[h][k] / MB:.2f}" for h in ("traced", "hwm")
                              for k in ("summarise", "write_report")),
                    f"{sum(st['hwm_cpu'].values()):.2f}")
            print("".join(f"{v:>18}" for v in vals), flush=True)
        for a, b in zip(rows, rows[1:]):
            k = (b["n"] - a["n"]) / 1000
            grow = {h: (max(b["steps"][h].values()) - max(a["steps"][h].values())) / MB / k
                    for h in ("traced", "hwm")}
            print(f"step growth per 1000 cases, {a['n']} -> {b['n']}: traced "
                  f"{grow['traced']:.3f} MB, HWM {grow['hwm']:.3f} MB (the larger step's peak)")
    print(f"after: {_uptime()}")
    if not args.keep and not args.out:
        import shutil

        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
