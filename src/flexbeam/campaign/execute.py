"""Where a campaign runs: local processes or a Dask cluster, in batches, with a progress bar."""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
import tomllib
from array import array
from asyncio import CancelledError as AsyncCancelledError
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import compress, islice, repeat

from ..config import parse_config
from .cases import Controllers, case_rows
from .spec import CampaignSpec, sample_case, spec_from_dict

__all__ = ["CampaignRun", "TableRows", "run_campaign", "run_batch", "batches", "iter_batches",
           "BATCH_SECONDS", "IN_FLIGHT_PER_WORKER", "check_campaign_size", "ROW_BYTES",
           "MEMORY_LIMIT", "peak_rss_bytes", "MEMORY_MEASURED_WITH", "probe_scheduler",
           "require_distributed"]

#: Target wall time of one task: a Dask task costs about 200 us, a case tens of ms, so a
#: batch of this length keeps the overhead below 0.1 %.
BATCH_SECONDS = 0.5
#: Cases per second of one C1 case of 1.5 s, for sizing batches before any was timed.
_CASES_PER_SECOND_GUESS = 25.0

_CACHE: dict[tuple, Controllers] = {}

#: Memory of one row of the table at most: a row kept whole (a dict of about 35 entries, as
#: every row was before session 17) takes about 2.3 kB; a C1 row in the columns 255 bytes.
ROW_BYTES = 3000
#: Rows a campaign keeps in memory at most (bytes).
MEMORY_LIMIT = 4e9
#: Batches a local pool holds submitted per worker process: enough that no worker waits for
#: work, and few enough that the parent's memory for pending batches does not grow with the
#: number of cases (every batch submitted at once kept one future, its case ids and its
#: list of rows per batch until the end of the run).
IN_FLIGHT_PER_WORKER = 4
_STATUS = "/proc/self/status"
#: How :attr:`CampaignRun.memory` is measured: the kernel's peak resident set size of each
#: process, ``VmHWM`` of ``/proc/self/status`` where there is one (Linux), else
#: ``getrusage(RUSAGE_SELF).ru_maxrss``. Not ``ru_maxrss`` on Linux: it keeps, across
#: ``exec``, the peak of the process that launched the command (a 250 MB Python that starts
#: ``flexbeam campaign`` made it report 250 MB for a 131 MB parent).
MEMORY_MEASURED_WITH = (
    ("VmHWM of /proc/self/status" if os.path.exists(_STATUS) else
     "getrusage(RUSAGE_SELF).ru_maxrss") + " of each process: its peak resident set size, "
    "which counts the pages a forked worker shares with the parent in both; a worker's "
    "value is read after each of its batches")


def peak_rss_bytes() -> int:
    """The peak resident set size of this process so far, in bytes: ``VmHWM`` of
    ``/proc/self/status`` where it exists, else ``getrusage(RUSAGE_SELF).ru_maxrss``
    (kilobytes on Linux, bytes on macOS); see :data:`MEMORY_MEASURED_WITH`."""
    try:
        with open(_STATUS) as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def check_campaign_size(cases: int, controllers) -> None:
    """Refuse, before any work, a campaign whose table would not fit :data:`MEMORY_LIMIT`.

    Raises
    ------
    ValueError
        With the estimate.
    """
    need = cases * len(controllers) * ROW_BYTES
    if need > MEMORY_LIMIT:
        raise ValueError(f"--cases = {cases}: the table of {len(controllers)} controller(s) "
                         f"needs about {need / 1e9:.1f} GB, above the {MEMORY_LIMIT / 1e9:.0f} "
                         "GB a campaign keeps in memory; run it in parts (another --seed each)")


def _controllers(config_text: str, source: str, law_bytes: bytes | None = None) -> Controllers:
    """The nominal controller of a config (and explicit law), built once per process."""
    key = (config_text, law_bytes)
    if key not in _CACHE:
        # every case's truth solves its frequency equation (brentq): with scipy.optimize
        # loaded, frequency_roots computes instead of keeping each case's roots on disk
        import scipy.optimize  # noqa: F401

        _CACHE.clear()
        law = None
        if law_bytes is not None:
            from ..outer.explicit import ExplicitLaw

            law = ExplicitLaw.from_bytes(law_bytes, "--law")
        _CACHE[key] = Controllers.build(parse_config(tomllib.loads(config_text), source), law)
    return _CACHE[key]


def run_batch(config_text: str, source: str, spec: dict, seed: int, case_ids: list[int],
              controllers: list[str], law_bytes: bytes | None = None) -> list[dict]:
    """Run a batch of cases (a Dask task or a pool job): plain data in, plain rows out.

    The BLAS thread pool is held at one thread, as Dask does for its workers: the matrices
    are tiny, and one pool per process on every core oversubscribes the machine (2.5x fewer
    cases per second on 2 cores).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _run_batch(config_text, source, spec, seed, case_ids, controllers, law_bytes)


def _measured_batch(config_text, source, spec, seed, case_ids, controllers, law_bytes=None):
    """:func:`run_batch`, then ``(rows, (host, pid, peak RSS bytes))`` of the process that
    ran it (a pool or Dask worker)."""
    rows = run_batch(config_text, source, spec, seed, case_ids, controllers, law_bytes)
    return rows, (socket.gethostname(), os.getpid(), peak_rss_bytes())


def _run_batch(config_text, source, spec, seed, case_ids, controllers, law_bytes=None):
    ctl = _controllers(config_text, source, law_bytes)
    sp = spec_from_dict(spec)
    modes = max(sp.truth_modes or ctl.cfg.simulation.truth_modes, ctl.cfg.modes)
    rows = []
    for cid in case_ids:
        case = sample_case(sp, seed, cid, modes)
        rows.extend(case_rows(ctl, case, controllers, sp.duration, sp.assumed_mismatch))
    return rows


def iter_batches(cases: int, size: int):
    """Case ids ``0..cases-1`` in consecutive batches of ``size``, each made when asked for."""
    for a in range(0, cases, size):
        yield list(range(a, min(a + size, cases)))


def batches(cases: int, size: int) -> list[list[int]]:
    """Case ids ``0..cases-1`` in consecutive batches of ``size`` (:func:`iter_batches`)."""
    return list(iter_batches(cases, size))


#: The array type code of a column whose values are all of one exact type (``bool`` before
#: ``int``: a bool is an int); any other value is kept as the object itself (a list column).
_TYPECODES = {float: "d", bool: "b", int: "q"}
_INT64 = (-(1 << 63), (1 << 63) - 1)


def _masked(v, none):
    return None if none else v


def _masked_bool(v, none):
    return None if none else bool(v)


class _Table:
    """The rows as they arrive, each put in its slot (by case, then by the order of the
    controllers), held as columns: the table is held once, sorted as it fills, and a row
    takes a fixed number of bytes, not a dict and its values.

    A key's column is an :class:`array.array` of 8-byte floats (``"d"``), 8-byte ints
    (``"q"``) or bytes (``"b"``, the booleans) while every value given to it is exactly a
    ``float``, an ``int`` in int64's range or a ``bool``, with a mask of the slots that are
    None; a column given any other value becomes a list of the values themselves (equal
    strings shared, as the controller's name). Read back, every value is the same
    (the same type and bits) as the one put in. A row whose keys are not the first row's,
    in the same order, is kept whole beside the columns. Each row is read back as a new
    dict (:class:`TableRows`). ``peaks`` keeps the peak RSS each worker process reported,
    by ``(host, pid)``."""

    def __init__(self, cases: int, controllers: list[str]):
        self._order = {c: i for i, c in enumerate(controllers)}
        self._k = len(controllers)
        self.slots = cases * self._k
        self.filled = bytearray(self.slots)
        self.keys: tuple | None = None
        self._index: dict = {}
        self._cols: list = []                # per key: array, list, or None (all None so far)
        self._none: list = []                # per key: bytearray of the None slots, or None
        self._shared: dict = {}
        self.other: dict[int, dict] = {}     # slot -> a row with other keys
        self.received = 0
        self.duplicates = 0
        self.peaks: dict[tuple, int] = {}

    @property
    def nbytes(self) -> int:
        """The bytes of the table's own buffers (columns, masks, slot flags): 8 a float or int
        column and 1 a bool column or mask, per slot; the rows kept whole and the objects of
        list columns not counted."""
        n = len(self.filled)
        for col, none in zip(self._cols, self._none):
            if isinstance(col, array):
                n += col.itemsize * len(col)
            elif isinstance(col, list):
                n += 8 * len(col)
            n += len(none) if none is not None else 0
        return n

    def _new_column(self, j: int, v) -> None:
        """The column of key ``j`` for its first value that is not None (the None slots
        before it stay marked in its mask)."""
        code = _TYPECODES.get(type(v))
        if code == "q" and not _INT64[0] <= v <= _INT64[1]:
            code = None
        if code is None:
            self._cols[j], self._none[j] = [None] * self.slots, None
        else:
            # one allocation of the final size (from a bytes of zeros, a second buffer as
            # large was made and freed per column: 0.8 MB of the heap left free at 10^5)
            self._cols[j] = array(code, (0,)) * self.slots

    def _to_list(self, j: int) -> None:
        self._cols[j] = list(self.column(j))
        self._none[j] = None

    def column(self, j: int):
        """Every slot's value of the ``j``-th key, as put in (holes give a 0 or a None)."""
        col, none = self._cols[j], self._none[j]
        if col is None:
            return repeat(None, self.slots)
        if isinstance(col, list):
            return iter(col)
        if none is None:
            return map(bool, col) if col.typecode == "b" else iter(col)
        return map(_masked_bool if col.typecode == "b" else _masked, col, none)

    def _put(self, j: int, i: int, v) -> None:
        col = self._cols[j]
        if v is None:
            if isinstance(col, list):
                col[i] = None
            else:
                if self._none[j] is None:
                    self._none[j] = bytearray(self.slots)
                self._none[j][i] = 1
            return
        if col is None:
            self._new_column(j, v)
            col = self._cols[j]
        if isinstance(col, list):
            # equal strings shared (the controller's name): only str, since equal values
            # of other types may differ (True == 1 == 1.0, 0.0 == -0.0)
            col[i] = self._shared.setdefault(v, v) if type(v) is str else v
            return
        code = _TYPECODES.get(type(v))
        if code != col.typecode or (code == "q" and not _INT64[0] <= v <= _INT64[1]):
            self._to_list(j)
            self._put(j, i, v)
            return
        col[i] = v
        if self._none[j] is not None:
            self._none[j][i] = 0

    def extend(self, rows: list[dict]) -> None:
        for r in rows:
            i = r["case_id"] * self._k + self._order[r["controller"]]
            if not 0 <= i < self.slots:
                raise RuntimeError(f"campaign: a row of case {r['case_id']} outside the "
                                   f"{self.slots // self._k} cases run")
            self.received += 1
            if self.filled[i]:
                self.duplicates += 1
                self.other.pop(i, None)
            self.filled[i] = 1
            if self.keys is None:
                self.keys = tuple(r)
                self._index = {k: j for j, k in enumerate(self.keys)}
                self._cols = [None] * len(self.keys)
                self._none = [None] * len(self.keys)
            if len(r) != len(self.keys) or any(a != b for a, b in zip(r, self.keys)):
                self.other[i] = r
                continue
            for j, v in enumerate(r.values()):
                self._put(j, i, v)

    def add(self, result) -> int:
        """Take a :func:`_measured_batch` result; returns its number of rows."""
        rows, (host, pid, peak) = result
        self.extend(rows)
        self.peaks[(host, pid)] = max(self.peaks.get((host, pid), 0), peak)
        return len(rows)

    def rows(self) -> TableRows:
        """The rows received, in order (the holes of a partial run left out)."""
        return TableRows(self)

    def memory(self) -> dict:
        """:attr:`CampaignRun.memory`: the parent's peak now, the workers' reported, and the
        bytes of the table's buffers (:attr:`nbytes`)."""
        peaks = list(self.peaks.values())
        return {"measured_with": MEMORY_MEASURED_WITH,
                "parent_peak_rss_bytes": peak_rss_bytes(),
                "workers_measured": len(peaks),
                "workers_peak_rss_bytes_max": max(peaks) if peaks else None,
                "workers_peak_rss_bytes_sum": sum(peaks) if peaks else None,
                "table_bytes": self.nbytes}


class TableRows(Sequence):
    """The rows of a campaign's table (:class:`CampaignRun`'s ``rows``), in order: a
    sequence of dicts, each made when it is read (iterating makes every row anew; a row
    changed by the caller does not change the table). Equal to a list of the same dicts."""

    def __init__(self, table: _Table):
        self._t = table
        self._slots = None                   # the filled slots, when there are holes

    def _filled(self):
        t = self._t
        if self._slots is None and t.filled.count(1) != t.slots:
            self._slots = array("q", (i for i, f in enumerate(t.filled) if f))
        return self._slots

    def __len__(self) -> int:
        return self._t.filled.count(1)

    def __iter__(self):
        t = self._t
        if t.keys is None:
            return iter(())
        keys = t.keys
        values = zip(*(t.column(j) for j in range(len(keys))))
        if not t.other:
            return (dict(zip(keys, v)) for v in compress(values, t.filled))
        return (t.other[i] if i in t.other else dict(zip(keys, v))
                for i, v in compress(enumerate(values), t.filled))

    def select(self, keys, controller: str | None = None) -> _Selected:
        """The rows (of ``controller`` only, if given) with only those of ``keys`` that the
        table has, each made as it is read: a pass that reads a few keys makes no dict of
        all of them (a row kept whole, with other keys, is given whole). Re-iterable."""
        return _Selected(self._t, tuple(keys), controller)

    def _row(self, i: int) -> dict:
        t = self._t
        if i in t.other:
            return t.other[i]
        out = {}
        for j, k in enumerate(t.keys):
            col, none = t._cols[j], t._none[j]
            if col is None or (none is not None and none[i]):
                out[k] = None
            elif isinstance(col, list) or col.typecode != "b":
                out[k] = col[i]
            else:
                out[k] = bool(col[i])
        return out

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"row {i} of {n}")
        i %= n
        slots = self._filled()
        return self._row(i if slots is None else slots[i])

    def __eq__(self, other):
        if isinstance(other, (TableRows, list, tuple)):
            return len(self) == len(other) and all(a == b for a, b in zip(self, other))
        return NotImplemented

    def __repr__(self) -> str:
        return f"<TableRows: {len(self)} rows>"


class _Selected:
    """:meth:`TableRows.select`: each pass a new iterator over the table's columns."""

    def __init__(self, table: _Table, keys: tuple, controller: str | None):
        self._t, self._keys, self._controller = table, keys, controller

    def __iter__(self):
        t = self._t
        if t.keys is None:
            return iter(())
        js = [t._index[k] for k in self._keys if k in t._index]
        keys = tuple(t.keys[j] for j in js)
        values = zip(*(t.column(j) for j in js)) if js else repeat((), t.slots)
        items = enumerate(values) if t.other else values
        keep = t.filled
        if self._controller is not None:
            # the slots of one controller: every k-th slot from its place in the order,
            # taken as the columns are read (no mask of the slots: N39, session 18)
            if self._controller not in t._order:
                return iter(())
            first = t._order[self._controller]
            items = islice(items, first, None, t._k)
            keep = islice(t.filled, first, None, t._k)
        if not t.other:
            return (dict(zip(keys, v)) for v in compress(items, keep))
        return (t.other[i] if i in t.other else dict(zip(keys, v))
                for i, v in compress(items, keep))


@dataclass
class CampaignRun:
    """The rows (sorted by case and controller) and how the run went."""

    #: A :class:`TableRows` from a run (a sequence of dicts, each made when read).
    rows: Sequence[dict]
    wall_time_s: float
    workers: int
    where: str
    batch_size: int
    #: Why the run stopped early (``"interrupted"`` by Ctrl-C, ``"scheduler lost: ..."``), or
    #: None for a complete run; the rows are then those of the cases that finished.
    partial: str | None = None
    #: Peak resident memory (bytes) of the parent at the end of the run and of each worker
    #: process as it reported after its last batch (:data:`MEMORY_MEASURED_WITH`): keys
    #: ``parent_peak_rss_bytes``, ``workers_measured`` (0 when the cases ran in the parent),
    #: ``workers_peak_rss_bytes_max``, ``workers_peak_rss_bytes_sum`` (None without workers).
    memory: dict | None = None

    @property
    def cases_done(self) -> int:
        """The cases with rows (counted along the sorted rows: no set of ids beside them;
        from a :class:`TableRows`, rows of their ``case_id`` only: 0.07 s at 10^5 cases, not
        0.38 s)."""
        select = getattr(self.rows, "select", None)
        n, last = 0, None
        for r in (select(("case_id",)) if select is not None else self.rows):
            if r["case_id"] != last:
                n, last = n + 1, r["case_id"]
        return n

    @property
    def cases_per_second(self) -> float:
        cases = self.cases_done
        return cases / self.wall_time_s if self.wall_time_s > 0 else float("inf")


def _ignore_sigint() -> None:
    """Pool workers leave Ctrl-C to the parent, which stops the run and keeps its rows."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def _stop_on_interrupt():
    """While a campaign gathers its results, Ctrl-C sets a flag (polled between batches)
    instead of raising inside whatever runs at that moment; outside the main thread the flag
    is never set."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    old = signal.signal(signal.SIGINT, lambda *a: stop.set())
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, old)


def _gather_pool(n_workers, parts, table, advance, stop, args, controllers, law_bytes):
    # build the nominal controller once here: forked workers inherit it (_CACHE) instead of
    # each designing it again (0.65 s per worker)
    _controllers(args[0], args[1], law_bytes)
    parts = iter(parts)
    limit = IN_FLIGHT_PER_WORKER * n_workers
    with ProcessPoolExecutor(max_workers=n_workers, initializer=_ignore_sigint) as pool:
        pending: dict = {}                   # future -> its number of cases

        def submit():
            while len(pending) < limit:
                ids = next(parts, None)
                if ids is None:
                    return
                pending[pool.submit(_measured_batch, *args, ids, controllers,
                                    law_bytes)] = len(ids)
        submit()
        while pending and not stop.is_set():
            done, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for fut in done:
                table.add(fut.result())
                advance(pending.pop(fut))
            if not stop.is_set():
                submit()
        if stop.is_set():
            pool.shutdown(wait=True, cancel_futures=True)
            for fut in pending:              # batches that were running when Ctrl-C came
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    table.add(fut.result())


#: Seconds without any result and without a reachable scheduler before a Dask run gives up.
SCHEDULER_SILENCE_S = 30.0


#: Seconds to connect to a scheduler and get its identity.
CONNECT_TIMEOUT_S = 10.0


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT_S) -> dict:
    """Connect to ``address`` and ask for its identity, within ``timeout`` seconds in all
    (a server that is not Dask, or a silent listener, would otherwise hold the client forever).

    Raises
    ------
    ConnectionError
        Naming the address: no connection, no answer in time, or not a Dask scheduler.
    """
    import asyncio

    async def ask():
        from distributed.comm import connect

        comm = await asyncio.wait_for(connect(address, timeout=timeout), timeout)
        try:
            await asyncio.wait_for(comm.write({"op": "identity", "reply": True}), timeout)
            return await asyncio.wait_for(comm.read(), timeout)
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(ask(), timeout))
    except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
        raise ConnectionError(f"--scheduler = {address!r}: no Dask scheduler answered within "
                              f"{timeout:g} s ({type(exc).__name__}: {exc})") from None
    except Exception as exc:           # a server speaking another protocol: any decode error
        raise ConnectionError(f"--scheduler = {address!r}: not a Dask scheduler "
                              f"({type(exc).__name__}: {exc})") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise ConnectionError(f"--scheduler = {address!r}: answered, but is not a Dask "
                              f"scheduler ({str(reply)[:80]!r})")
    return reply


def require_distributed() -> None:
    """Check that the optional dependency of Dask campaigns is installed.

    Raises
    ------
    ImportError
        Saying how to install it (``pip install 'flexbeam[dask]'``).
    """
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ImportError("--scheduler (a Dask campaign) needs the optional dependency "
                          "'distributed': pip install 'flexbeam[dask]'") from None


def _gather_dask(scheduler, parts, table, advance, stop, args, controllers, silence,
                 law_bytes=None):
    require_distributed()
    from distributed import Client
    from distributed import as_completed as dask_completed

    probe_scheduler(scheduler)
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"--scheduler = {scheduler!r}: cannot connect ({exc})") from None
    partial = None
    with client:
        try:
            n_workers = len(client.scheduler_info().get("workers", {}))
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"--scheduler = {scheduler!r}: no answer ({exc})") from None
        config_text, source, spec_d, seed = args
        law_future = client.scatter(law_bytes, broadcast=True) if law_bytes else None
        # the futures not yet received; a received one is dropped, so that the cluster
        # releases its rows instead of holding a second copy of the table
        pending = {client.submit(_measured_batch, *args, ids, controllers, law_future,
                                 key=f"flexbeam-campaign-{seed}-{ids[0]}-{len(ids)}-"
                                 f"{'-'.join(controllers)}-{'law' if law_bytes else 'online'}",
                                 retries=3) for ids in parts}
        ac = dask_completed(list(pending))
        last = time.monotonic()
        while not ac.is_empty() and not stop.is_set():
            if not ac.has_ready():
                if client.status != "running" and time.monotonic() - last > silence:
                    partial = (f"scheduler lost: {scheduler} (no connection for "
                               f"{silence:g} s)")
                    break
                time.sleep(0.05)
                continue
            last = time.monotonic()
            try:
                ready = ac.next_batch(block=False)
                while ready:                 # each future let go as soon as it is read
                    n = table.add(ready[-1].result())
                    pending.discard(ready.pop())
                    advance(n // len(controllers))
            except (OSError, TimeoutError, CancelledError, AsyncCancelledError) as exc:
                # a future cancelled because the scheduler connection was lost
                partial = f"scheduler lost: {scheduler} ({type(exc).__name__}: {exc})"
                break
        if stop.is_set() or partial:
            try:
                client.cancel(list(pending))
            except (OSError, TimeoutError):
                pass
    return n_workers, partial


def run_campaign(config_text: str, source: str, spec: CampaignSpec, *, cases: int, seed: int,
                 controllers: list[str], scheduler: str | None = None,
                 workers: int | None = None, batch_size: int | None = None,
                 progress: bool = True, on_progress=None,
                 silence: float = SCHEDULER_SILENCE_S, law_bytes: bytes | None = None
                 ) -> CampaignRun:
    """Run ``cases`` cases with each of ``controllers``.

    Parameters
    ----------
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask distributed scheduler; default: local processes.
    workers : int, optional
        Local processes (default: the CPUs of this machine); ignored with a scheduler.
    batch_size : int, optional
        Cases per task (default: about :data:`BATCH_SECONDS` of work).
    on_progress : callable, optional
        Called as ``on_progress(cases_done, cases)`` after each batch (for a GUI or a log).
    silence : float
        With a scheduler: seconds without a connection and without results before the run
        stops as ``partial = "scheduler lost: ..."``.
    law_bytes : bytes, optional
        The bytes of an explicit-law file: C1's outer loop runs from it in every case (the
        rows then say how many periods it served and how many fell back).

    The table does not depend on ``workers``, ``batch_size`` or where it runs: each case draws
    from its own seed stream and each run starts from a fresh planner state. A task lost with
    a worker is run again by the scheduler; rows are keyed by case, and a duplicate would be
    an error, not a second count.

    Ctrl-C (``KeyboardInterrupt``) stops the run within about one batch: queued batches are
    cancelled, and the result is marked ``partial = "interrupted"`` with the rows of the
    cases that finished. A scheduler lost mid-run gives ``partial = "scheduler lost: ..."``
    with the rows received.
    """
    from tqdm import tqdm

    if cases < 1:
        raise ValueError(f"--cases = {cases}: must be >= 1")
    check_campaign_size(cases, controllers)
    import tomllib

    from ..config import parse_config
    from .spec import check_spec_against_config

    try:
        data = tomllib.loads(config_text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{source}: not valid TOML ({exc})") from None
    check_spec_against_config(spec, parse_config(data, source))
    per_case = len(controllers) / _CASES_PER_SECOND_GUESS
    size = batch_size or max(1, int(BATCH_SECONDS / per_case))
    parts = iter_batches(cases, size)
    spec_d = spec.as_dict()
    t0 = time.perf_counter()
    table = _Table(cases, controllers)
    bar = tqdm(total=cases, desc="campaign", unit="case", disable=not progress, leave=False)
    done = [0]

    def advance(n):
        bar.update(n)
        done[0] += n
        if on_progress is not None:
            on_progress(done[0], cases)
    partial = None
    with _stop_on_interrupt() as stop:
        if scheduler:
            n_workers, partial = _gather_dask(scheduler, parts, table, advance, stop, (
                config_text, source, spec_d, seed), controllers, silence, law_bytes)
            where = scheduler
        else:
            n_workers = workers or os.cpu_count() or 1
            where = "local"
            if n_workers == 1:
                for ids in parts:
                    if stop.is_set():
                        break
                    table.extend(run_batch(config_text, source, spec_d, seed, ids,
                                           controllers, law_bytes))
                    advance(len(ids))
            else:
                _gather_pool(n_workers, parts, table, advance, stop,
                             (config_text, source, spec_d, seed), controllers, law_bytes)
        if stop.is_set():
            partial = "interrupted"
    bar.close()
    expected = table.received if partial else cases * len(controllers)
    if table.duplicates or table.received != expected:
        raise RuntimeError(f"campaign: {table.received} rows for {cases} cases x "
                           f"{len(controllers)} controllers ({table.duplicates} duplicates)")
    return CampaignRun(rows=table.rows(), wall_time_s=time.perf_counter() - t0,
                       workers=n_workers, where=where, batch_size=size, partial=partial,
                       memory=table.memory())
