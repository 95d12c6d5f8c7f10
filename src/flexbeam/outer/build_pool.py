"""Worker processes that keep a mirror of a build's state and run its independent tasks."""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["MirrorPool"]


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
