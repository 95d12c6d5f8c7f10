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
``memory``). The table's size is measured, not assumed: the rows of 96 cases are run in
this process and pickled in batches, 20000 rows are unpickled as batches reach the parent,
and the resident memory that holds them (``VmRSS`` after less before) gives the bytes per
row, times the rows of the size.
The last lines give the growth per 1000 cases between consecutive sizes: of the parent, of
the parent less the table (what grows beyond the table), and of the largest worker.

Then the summary and report step alone, on each run's own rows: a fresh process reads the
run's ``results.csv`` (:func:`~flexbeam.campaign.summary.read_table`), draws one small
report to warm matplotlib up, and measures ``summarise`` and ``write_report`` once with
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


def bytes_per_row(cases: int = 96, rows: int = 20000) -> tuple[float, float]:
    """The memory one row of the table takes in the parent: the rows of ``cases`` cases are
    run here in batches of 12 (about the campaign's batch of 0.5 s) and pickled; ``rows``
    rows are then unpickled batch by batch, as batches reach the parent. Returns the bytes
    per row of resident memory (``VmRSS`` before and after, allocator overhead included)
    and of Python's allocations (:mod:`tracemalloc`, on a second copy)."""
    from flexbeam.campaign.execute import run_batch
    from flexbeam.campaign.spec import load_spec

    spec = load_spec(str(SPEC)).as_dict()
    text = CONFIG.read_text()
    blobs = [pickle.dumps(run_batch(text, str(CONFIG), spec, 3, list(range(a, a + 12)),
                                    ["c1"])) for a in range(0, cases, 12)]

    def table():
        out, i = [], 0
        while len(out) < rows:
            out.extend(pickle.loads(blobs[i % len(blobs)]))
            i += 1
        return out

    before = _rss()
    held = table()
    rss = (_rss() - before) / len(held)
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    again = table()
    traced = (tracemalloc.get_traced_memory()[0] - base) / len(again)
    tracemalloc.stop()
    del held, again
    return rss, traced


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

    rows = read_table(Path(results))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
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
    args = ap.parse_args(argv)
    if args.measure_steps:                    # the child of the step measurement
        print(json.dumps(measure_steps(args.measure_steps)))
        return 0
    sizes = [int(s) for s in args.sizes.split(",")]
    if any(s < 1 for s in sizes):
        raise SystemExit(f"--sizes = {args.sizes!r}: every size must be >= 1")
    if args.max_cases is not None:
        sizes = [s for s in sizes if s <= args.max_cases]
    if not sizes:
        raise SystemExit(f"--max-cases = {args.max_cases}: no size left of {args.sizes!r}")
    exe = Path(sys.executable).parent / "flexbeam"
    row_bytes, traced = bytes_per_row()
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="flexbeam-memory-"))
    print(f"before: {_uptime()}")
    print(f"table: {row_bytes:.0f} bytes per row resident ({traced:.0f} allocated by Python), "
          "20000 C1 rows unpickled in batches of 12")
    rows = []
    for n in sizes:
        out = base / f"campaign-{n}"
        cmd = [str(exe), "campaign", args.config, "--spec", str(SPEC), "--controllers", "c1",
               "--seed", "3", "--workers", "2", "--cases", str(n), "--force", "--out", str(out)]
        started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        r = sample_run(cmd, args.interval)
        summary = json.loads((out / "summary.json").read_text())
        r.update(n=n, table=n * row_bytes, started=started, own=summary.get("memory"))
        rows.append(r)
        print(f"  {n} cases: started {started}, {r['wall']:.1f} s, {r['samples']} samples, "
              f"{r['workers']} workers; {_uptime()}", flush=True)
    head = ("cases", "wall (s)", "cases/s", "parent MB", "worker MB", "sum RSS MB",
            "sum PSS MB", "table MB", "parent-table MB", "own: parent", "own: workers")
    print("\nPeak resident memory (MB = MiB = 2^20 bytes); 'own' = the campaign's summary.json")
    print("".join(f"{h:>16}" for h in head))
    for r in rows:
        own = r["own"] or {}
        vals = (r["n"], f"{r['wall']:.1f}", f"{r['n'] / r['wall']:.1f}",
                f"{r['parent'] / MB:.1f}", f"{r['worker'] / MB:.1f}", f"{r['sum'] / MB:.1f}",
                f"{r['pss'] / MB:.1f}", f"{r['table'] / MB:.1f}",
                f"{(r['parent'] - r['table']) / MB:.1f}",
                f"{own['parent_peak_rss_bytes'] / MB:.1f}" if own else "-",
                f"{own['workers_peak_rss_bytes_max'] / MB:.1f}" if own else "-")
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
