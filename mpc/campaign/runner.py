"""Run a campaign on Dask distributed: every missing scenario once, results as they finish.

:func:`run_campaign` expands the spec (:func:`~mpc.campaign.scenarios.expand`), drops the
scenarios the directory already holds (resume is the default), and submits the rest in
batches (one Dask task each) to a :class:`distributed.LocalCluster` of ``workers``
processes, or to an existing scheduler (``scheduler="tcp://host:8786"``), or to a given
``client``. Each finished batch becomes one part file of the table
(:class:`~mpc.campaign.store.ResultStore`); the parts are compacted at the end.

Nothing is lost, nothing done twice:

- a scenario id is recorded at most once (the driver writes, and drops ids it has);
- a worker that dies takes its batch with it: the scheduler reruns that batch on another
  worker (``distributed.scheduler.allowed-failures`` deaths, then the batch is recorded
  as failed with the error); a batch's rows exist only once it has returned;
- a scenario that raises is a row with ``status = "error"`` (:func:`~mpc.campaign.worker.run_scenario`);
- a directory holds one campaign (by name); changed settings add their new scenarios.

Workers get single-threaded BLAS (:data:`WORKER_ENV`): two workers on two cores must not
each start a BLAS thread per core.
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mpc.campaign.scenarios import Scenario, expand
from mpc.campaign.spec import CampaignError, CampaignSpec
from mpc.campaign.store import ResultStore
from mpc.campaign.worker import run_batch

logger = logging.getLogger(__name__)

__all__ = ["RunSummary", "WORKER_ENV", "run_campaign"]

#: Environment of local worker processes.
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@dataclass
class RunSummary:
    """What one :func:`run_campaign` call did.

    Attributes:
        total: scenarios in the spec; skipped: already in the directory; submitted: run now
            (after ``limit``); recorded: rows written now; failed: of those, status 'error'.
        wall_time_s: the call's wall time (s), cluster start included; first_result_s: time
            from submission to the first finished batch (startup and builds, s).
        workers: worker processes the scheduler had at submission.
    """

    total: int
    skipped: int
    submitted: int = 0
    recorded: int = 0
    failed: int = 0
    wall_time_s: float = 0.0
    first_result_s: float = float("nan")
    workers: int = 0
    out: Path = field(default_factory=Path)


def _batches(todo: list[Scenario], size: int) -> list[list[Scenario]]:
    return [todo[i : i + size] for i in range(0, len(todo), size)]


def _batch_size(n: int, workers: int) -> int:
    """About 32 batches per worker (the last batches end close together: 8 per worker left
    one worker idle for seconds at the end of a 200-scenario campaign), at most 16 scenarios
    each (a part file every few seconds)."""
    return max(1, min(16, math.ceil(n / max(1, 32 * workers))))


def _failed_rows(batch: list[Scenario], error: str) -> list[dict[str, Any]]:
    from mpc.campaign.worker import nan_metrics

    now = time.time()
    return [{**sc.parameters(), **nan_metrics(), "error": error, "wall_time_s": 0.0, "worker": "",
             "finished_at": now} for sc in batch]


def _client(stack: ExitStack, workers: int, scheduler: str | None) -> Any:
    from distributed import Client, LocalCluster

    if scheduler is not None:
        return stack.enter_context(Client(scheduler, timeout="30s"))
    os.environ.update({k: os.environ.get(k, v) for k, v in WORKER_ENV.items()})  # spawned workers inherit it
    import dask

    quiet = logging.getLogger("mpc").getEffectiveLevel() > logging.INFO
    # No statistical profiler (a stack sample every 10 ms) in workers that only run closed loops.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                   dashboard_address=None, env=dict(WORKER_ENV),
                                                   silence_logs=logging.ERROR if quiet else logging.INFO))
    return stack.enter_context(Client(cluster))


def run_campaign(spec: CampaignSpec, out: str | Path, *, workers: int = 2, scheduler: str | None = None,
                 client: Any = None, limit: int | None = None, batch_size: int | None = None,
                 retries: int = 1, retry_failed: bool = False, progress: bool = False,
                 on_batch: Callable[[Any, list[dict[str, Any]]], None] | None = None) -> RunSummary:
    """Run every scenario of ``spec`` not yet in ``out`` (at most ``limit`` of them).

    Args:
        workers: local worker processes (ignored with ``scheduler`` or ``client``).
        scheduler: address of a running Dask scheduler (its workers need pinmpc importable).
        client: an existing ``distributed.Client`` (the caller owns it).
        batch_size: scenarios per task (default: about 8 tasks per worker, at most 16 each).
        retries: Dask retries of a batch that raised (a scenario's own error never raises).
        retry_failed: run again the scenarios recorded with an error (their new row replaces
            the old one once it succeeds).
        progress: a tqdm bar (scenarios, time left) on stderr.
        on_batch: called as ``on_batch(client, rows)`` after each batch is recorded.
    """
    start = time.perf_counter()
    store = ResultStore(out)
    previous = store.read_spec()
    if previous is not None and previous.get("name") != spec.name:
        raise CampaignError(f"--out {store.root}: holds campaign '{previous.get('name')}', not '{spec.name}' "
                            "(give another directory)")
    current = spec.model_dump(mode="json")
    if previous is not None and previous != current:
        logger.warning("%s: the campaign's settings changed since its last run; its rows stay, the new settings' "
                       "scenarios are added", store.root)
    store.create()
    store.write_spec(current)
    scenarios = expand(spec)
    done = store.done_ids(failed=not retry_failed)
    todo = [sc for sc in scenarios if sc.id not in done]
    summary = RunSummary(total=len(scenarios), skipped=len(scenarios) - len(todo), out=Path(out))
    if limit is not None:
        todo = todo[: max(0, int(limit))]
    summary.submitted = len(todo)
    if not todo:
        store.compact()
        summary.wall_time_s = time.perf_counter() - start
        return summary
    keep = spec.output.trajectories
    with ExitStack() as stack:
        if client is None:
            client = _client(stack, workers, scheduler)
        summary.workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        size = batch_size or _batch_size(len(todo), max(1, summary.workers or workers))
        bar = _progress(stack, len(todo)) if progress else None
        summary = _collect(client, store, _batches(todo, size), done, keep, retries, bar, on_batch, summary)
    store.compact()
    summary.wall_time_s = time.perf_counter() - start
    return summary


def _progress(stack: ExitStack, total: int) -> Any:
    from tqdm import tqdm

    return stack.enter_context(tqdm(total=total, unit="scenario", desc="campaign", smoothing=0.1))


def _collect(client: Any, store: ResultStore, batches: list[list[Scenario]], done: set[str], keep: bool,
             retries: int, bar: Any, on_batch: Any, summary: RunSummary) -> RunSummary:
    from distributed import as_completed

    submitted = time.perf_counter()
    futures, by_key = [], {}
    for batch in batches:
        fut = client.submit(run_batch, batch, keep, key=f"campaign-batch-{batch[0].id}-{len(batch)}",
                            retries=retries)
        futures.append(fut)
        by_key[fut.key] = batch
    try:
        for fut in as_completed(futures):
            batch = by_key[fut.key]
            try:
                results = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after repeated deaths
                results = [(row, None) for row in _failed_rows(batch, f"{type(exc).__name__}: {exc}")]
            rows = []
            for row, trajectory in results:
                if row["scenario_id"] in done:
                    continue
                done.add(row["scenario_id"])
                rows.append(row)
                if trajectory is not None:
                    store.save_trajectory(row["scenario_id"], trajectory)
            store.append(rows)
            if math.isnan(summary.first_result_s):
                summary.first_result_s = time.perf_counter() - submitted
            summary.recorded += len(rows)
            summary.failed += sum(r["status"] != "ok" for r in rows)
            if bar is not None:
                bar.update(len(batch))
                bar.set_postfix(failed=summary.failed, refresh=False)
            if on_batch is not None:
                on_batch(client, rows)
    except BaseException:
        client.cancel(futures)
        raise
    return summary

