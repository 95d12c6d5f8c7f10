"""Where a campaign runs: local processes or a Dask cluster, in batches, with a progress bar."""

from __future__ import annotations

import os
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from ..config import parse_config
from .cases import Controllers, case_rows
from .spec import CampaignSpec, sample_case, spec_from_dict

__all__ = ["CampaignRun", "run_campaign", "run_batch", "batches", "BATCH_SECONDS"]

#: Target wall time of one task: a Dask task costs about 200 us, a case tens of ms, so a
#: batch of this length keeps the overhead below 0.1 %.
BATCH_SECONDS = 0.5
#: Cases per second of one C1 case of 1.5 s, for sizing batches before any was timed.
_CASES_PER_SECOND_GUESS = 25.0

_CACHE: dict[str, Controllers] = {}


def _controllers(config_text: str, source: str) -> Controllers:
    """The nominal controller of a config, built once per process."""
    if config_text not in _CACHE:
        _CACHE.clear()
        _CACHE[config_text] = Controllers.build(parse_config(tomllib.loads(config_text), source))
    return _CACHE[config_text]


def run_batch(config_text: str, source: str, spec: dict, seed: int, case_ids: list[int],
              controllers: list[str]) -> list[dict]:
    """Run a batch of cases (a Dask task or a pool job): plain data in, plain rows out.

    The BLAS thread pool is held at one thread, as Dask does for its workers: the matrices
    are tiny, and one pool per process on every core oversubscribes the machine (2.5x fewer
    cases per second on 2 cores).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _run_batch(config_text, source, spec, seed, case_ids, controllers)


def _run_batch(config_text, source, spec, seed, case_ids, controllers):
    ctl = _controllers(config_text, source)
    sp = spec_from_dict(spec)
    modes = max(sp.truth_modes or ctl.cfg.simulation.truth_modes, ctl.cfg.modes)
    rows = []
    for cid in case_ids:
        case = sample_case(sp, seed, cid, modes)
        rows.extend(case_rows(ctl, case, controllers, sp.duration, sp.assumed_mismatch))
    return rows


def batches(cases: int, size: int) -> list[list[int]]:
    """Case ids ``0..cases-1`` in consecutive batches of ``size``."""
    return [list(range(a, min(a + size, cases))) for a in range(0, cases, size)]


@dataclass
class CampaignRun:
    """The rows (sorted by case and controller) and how the run went."""

    rows: list[dict]
    wall_time_s: float
    workers: int
    where: str
    batch_size: int

    @property
    def cases_per_second(self) -> float:
        cases = len({r["case_id"] for r in self.rows})
        return cases / self.wall_time_s if self.wall_time_s > 0 else float("inf")


def _sorted(rows: list[dict], controllers: list[str]) -> list[dict]:
    order = {c: i for i, c in enumerate(controllers)}
    return sorted(rows, key=lambda r: (r["case_id"], order[r["controller"]]))


def run_campaign(config_text: str, source: str, spec: CampaignSpec, *, cases: int, seed: int,
                 controllers: list[str], scheduler: str | None = None,
                 workers: int | None = None, batch_size: int | None = None,
                 progress: bool = True, on_progress=None) -> CampaignRun:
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

    The table does not depend on ``workers``, ``batch_size`` or where it runs: each case draws
    from its own seed stream and each run starts from a fresh planner state. A task lost with
    a worker is run again by the scheduler; rows are keyed by case, and a duplicate would be
    an error, not a second count.
    """
    from tqdm import tqdm

    if cases < 1:
        raise ValueError(f"--cases = {cases}: must be >= 1")
    per_case = len(controllers) / _CASES_PER_SECOND_GUESS
    size = batch_size or max(1, int(BATCH_SECONDS / per_case))
    parts = batches(cases, size)
    spec_d = spec.as_dict()
    t0 = time.perf_counter()
    rows: list[dict] = []
    bar = tqdm(total=cases, desc="campaign", unit="case", disable=not progress, leave=False)
    done = [0]

    def advance(n):
        bar.update(n)
        done[0] += n
        if on_progress is not None:
            on_progress(done[0], cases)
    if scheduler:
        from distributed import Client

        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"--scheduler = {scheduler!r}: cannot connect ({exc})") from None
        with client:
            n_workers = len(client.scheduler_info().get("workers", {}))
            futs = [client.submit(run_batch, config_text, source, spec_d, seed, ids,
                                  controllers, key=f"flexbeam-campaign-{seed}-{ids[0]}-"
                                  f"{len(ids)}-{'-'.join(controllers)}", retries=3)
                    for ids in parts]
            from distributed import as_completed as dask_completed

            for fut in dask_completed(futs):
                part = fut.result()
                rows.extend(part)
                advance(len(part) // len(controllers))
        where = scheduler
    else:
        n_workers = workers or os.cpu_count() or 1
        if n_workers == 1:
            for ids in parts:
                rows.extend(run_batch(config_text, source, spec_d, seed, ids, controllers))
                advance(len(ids))
        else:
            with ProcessPoolExecutor(max_workers=n_workers) as pool:
                futs = {pool.submit(run_batch, config_text, source, spec_d, seed, ids,
                                    controllers): ids for ids in parts}
                for fut in as_completed(futs):
                    rows.extend(fut.result())
                    advance(len(futs[fut]))
        where = "local"
    bar.close()
    keys = [(r["case_id"], r["controller"]) for r in rows]
    if len(set(keys)) != len(keys) or len(keys) != cases * len(controllers):
        raise RuntimeError(f"campaign: {len(keys)} rows for {cases} cases x {len(controllers)} "
                           f"controllers ({len(keys) - len(set(keys))} duplicates)")
    return CampaignRun(rows=_sorted(rows, controllers), wall_time_s=time.perf_counter() - t0,
                       workers=n_workers, where=where, batch_size=size)
