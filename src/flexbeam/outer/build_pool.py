"""Worker processes that keep a mirror of a build's state and run its independent tasks."""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["MirrorPool", "DaskMirror"]

#: The mirrors a Dask worker process holds, by build: ``[state, deltas applied, lock]``.
_MIRRORS: dict = {}


def _worker(conn, factory: Callable[[], Any]) -> None:
    """The loop of one worker: build the state, then apply updates and run tasks in the order
    received (``("apply", delta)``, ``("task", index, payload)``, ``("stop",)``)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        state = factory()
        while True:
            msg = conn.recv()
            if msg[0] == "stop":
                break
            if msg[0] == "apply":
                state.apply(msg[1])
                continue
            try:
                conn.send(("done", msg[1], [state.task(p) for p in msg[2]]))
            except Exception as exc:           # reported to the caller, which re-raises
                conn.send(("error", msg[1], repr(exc)))
    conn.close()


class MirrorPool:
    r"""``workers`` local processes, each holding a mirror of a build's state.

    The state is an object with ``apply(delta)`` (the same update the caller applies to its
    own copy) and ``task(payload)`` (a pure function of the state and the payload); each
    worker builds its own with ``factory()`` (a picklable callable). :meth:`run` sends
    chunks of tasks to the idle workers and returns the results in the order of the
    payloads, so what a build computes does not depend on the number of workers.

    Parameters
    ----------
    workers : int
        Processes (>= 1).
    factory : callable
        Builds the state in a worker.
    """

    def __init__(self, workers: int, factory: Callable[[], Any]):
        import multiprocessing as mp

        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers = {workers!r}: must be an integer >= 1")
        ctx = mp.get_context()            # the platform's default, as the campaigns' pools
        self._conns, self._procs = [], []
        for _ in range(workers):
            here, there = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(there, factory), daemon=True)
            proc.start()
            there.close()
            self._conns.append(here)
            self._procs.append(proc)

    def apply(self, delta) -> None:
        """Send an update of the state to every worker."""
        for c in self._conns:
            c.send(("apply", delta))

    def run(self, payloads: list) -> list:
        """Results of ``state.task(p)`` for every payload, in the payloads' order (sent in
        chunks of consecutive payloads, about four per worker).

        Raises
        ------
        RuntimeError
            If a task raised in a worker (with its message) or a worker died.
        """
        from multiprocessing.connection import wait

        size = max(1, -(-len(payloads) // (4 * len(self._conns))))
        chunks = [payloads[i:i + size] for i in range(0, len(payloads), size)]
        results: list = [None] * len(chunks)
        nxt, busy = 0, {}
        idle = list(self._conns)
        while nxt < len(chunks) or busy:
            while idle and nxt < len(chunks):
                c = idle.pop()
                c.send(("task", nxt, chunks[nxt]))
                busy[c] = nxt
                nxt += 1
            for c in wait(list(busy)):
                try:
                    kind, i, res = c.recv()
                except (EOFError, OSError):
                    raise RuntimeError("a build worker process died") from None
                if kind == "error":
                    raise RuntimeError(f"build tasks of chunk {i} failed in a worker: {res}")
                results[i] = res
                del busy[c]
                idle.append(c)
        return [r for chunk in results for r in chunk]

    def close(self) -> None:
        """Stop the workers."""
        for c in self._conns:
            try:
                c.send(("stop",))
                c.close()
            except (OSError, BrokenPipeError):
                pass
        for p in self._procs:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()

    def __enter__(self) -> "MirrorPool":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


def _dask_chunk(build: str, factory: Callable[[], Any], deltas: list, payloads: list) -> list:
    """A chunk of tasks on a Dask worker: the worker's mirror of ``build`` (made by
    ``factory`` once per process) brought up to date with ``deltas`` (every update so far, in
    order; only the new ones are applied), then ``state.task`` of each payload. One chunk at a
    time per process (a lock), as a task changes the state while it runs."""
    import threading

    from threadpoolctl import threadpool_limits

    entry = _MIRRORS.setdefault(build, [None, 0, threading.Lock()])
    with entry[2], threadpool_limits(limits=1):
        if entry[0] is None:
            entry[0] = factory()
        for d in deltas[entry[1]:]:
            entry[0].apply(d)
        entry[1] = len(deltas)
        return [entry[0].task(p) for p in payloads]


def _forget(build: str) -> None:
    """Drop a finished build's mirror from a Dask worker process."""
    _MIRRORS.pop(build, None)


class DaskMirror:
    r"""The interface of :class:`MirrorPool` on a Dask scheduler (as the campaigns use).

    Every update is scattered to all workers once (:meth:`apply`); a chunk of tasks carries
    the list of all updates so far, and a worker applies those its mirror has not seen
    (:func:`_dask_chunk`). The results come back in the order of the payloads.

    Parameters
    ----------
    scheduler : str
        ``tcp://HOST:PORT`` of a running Dask scheduler.
    factory : callable
        Builds the state on a worker (picklable).
    chunks_per_worker : int
        Chunks a round is cut into, per worker of the scheduler.

    Raises
    ------
    ConnectionError
        Naming the address, when the scheduler cannot be reached.
    ImportError
        Saying how to install ``distributed``.
    """

    def __init__(self, scheduler: str, factory: Callable[[], Any], chunks_per_worker: int = 4):
        import uuid

        from ..campaign.execute import probe_scheduler, require_distributed

        require_distributed()
        from distributed import Client

        probe_scheduler(scheduler)
        try:
            self._client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"--scheduler = {scheduler!r}: cannot connect ({exc})") from None
        self._factory = factory
        self._build = uuid.uuid4().hex
        self._deltas: list = []
        self._per = int(chunks_per_worker)

    def apply(self, delta) -> None:
        """Scatter an update to every worker."""
        # one item in a list: Dask scatters the items of a list separately
        self._deltas.append(self._client.scatter([delta], broadcast=True, hash=False)[0])

    def run(self, payloads: list) -> list:
        """Results of ``state.task(p)`` for every payload, in the payloads' order."""
        workers = max(1, len(self._client.scheduler_info().get("workers", {})))
        size = max(1, -(-len(payloads) // (self._per * workers)))
        futs = [self._client.submit(_dask_chunk, self._build, self._factory, self._deltas,
                                    payloads[i:i + size], pure=False, retries=3)
                for i in range(0, len(payloads), size)]
        return [r for chunk in self._client.gather(futs) for r in chunk]

    def close(self) -> None:
        """Drop the workers' mirrors, release the updates and close the connection."""
        try:
            self._client.run(_forget, self._build)
        except (OSError, TimeoutError):
            pass
        self._deltas.clear()
        self._client.close()

    def __enter__(self) -> "DaskMirror":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()
