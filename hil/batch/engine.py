"""The batch engine: many independent runs on Dask distributed, a process pool or here.

``run_batch(fn, runs, ...)`` calls ``fn(*run.args)`` once per :class:`Run` and returns the
rows in the order of ``runs``. Engines:

* ``dask`` (default): an embedded :class:`distributed.LocalCluster` sized to the machine (one
  single-threaded worker process per core), or an existing cluster at ``scheduler``
  (``tcp://HOST:PORT``) or ``DASK_SCHEDULER_ADDRESS``. A task holds several runs (Dask's
  overhead is about 1 ms a task; a run is seconds, so batching is for many short runs); a
  task whose worker dies is rerun on another worker (the scheduler's
  ``allowed-failures``), one that raises is retried ``retries`` times.
* ``process``: a :class:`~concurrent.futures.ProcessPoolExecutor` (the pre-Dask path).
* ``inline``: this process, one run after the other.

Every finished task's runs are appended at once to the results table when one is given; a
run whose id is already there is not run again (its stored row is returned), so a batch
killed midway loses nothing finished and its rerun does only the rest.
"""

from __future__ import annotations

import math
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from hil.batch.results import Finished, ResultsTable
from hil.errors import HilInitializationError

ENGINES = ("dask", "process", "inline")
#: seconds to reach an existing scheduler before giving up
CONNECT_TIMEOUT_S = 5.0
#: how often the scheduler reruns a task whose worker died
ALLOWED_FAILURES = 3
_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|inproc)://[^\s:/]+(:\d{1,5})?/?$")


@dataclass(frozen=True, slots=True)
class Run:
    """One run of a batch: its id, a label for people, its seed and ``fn``'s arguments."""

    run_id: str
    label: str
    seed: int
    args: tuple[Any, ...]


def default_failed(row: dict[str, Any]) -> bool:
    """A run failed when its verdict is UNSAFE, a false trip or unstable."""
    v = str(row.get("verdict", ""))
    return v.startswith("UNSAFE") or v == "FALSE TRIP" or v == "unstable"


def default_score(row: dict[str, Any]) -> float:
    """How close a run came to failing: its ``worst_goal_ratio`` (NaN when it has none)."""
    v = row.get("worst_goal_ratio")
    return float(v) if isinstance(v, int | float) else math.nan


def _run_chunk(
    fn: Callable[..., dict[str, Any]], runs: Sequence[Run]
) -> list[tuple[str, dict[str, Any], float]]:
    """Run a task's runs one after the other (in a worker): (id, row, wall seconds)."""
    out = []
    for r in runs:
        t0 = time.perf_counter()
        row = fn(*r.args)
        out.append((r.run_id, row, time.perf_counter() - t0))
    return out


def check_scheduler(address: str) -> str:
    """A scheduler address as Dask takes it; anything else is a one-line error."""
    a = address.strip()
    m = _ADDRESS.match(a)
    port = a.rsplit(":", 1)[-1].rstrip("/") if m and m.group(2) else None
    if not m or (port is not None and not 1 <= int(port) <= 65535):
        raise HilInitializationError(
            f"--scheduler {address!r}: not a Dask scheduler address (expected tcp://HOST:PORT, "
            "port 1..65535)"
        )
    return a


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None) -> Iterator[Any]:
    """A :class:`distributed.Client`: to ``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), else
    to an embedded ``LocalCluster`` of ``workers`` single-threaded processes (default: one
    per core), closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    with dask.config.set({"distributed.scheduler.allowed-failures": ALLOWED_FAILURES}):
        if address is not None:
            address = check_scheduler(address)
            try:
                client = Client(address, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError) as e:
                first = (str(e).splitlines() or [type(e).__name__])[0]
                raise HilInitializationError(
                    f"--scheduler {address}: no Dask scheduler reachable within "
                    f"{CONNECT_TIMEOUT_S:g} s ({first})"
                ) from None
            try:
                yield client
            finally:
                client.close()
            return
        import logging

        n = workers or os.cpu_count() or 1
        with (
            LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=logging.ERROR,
            ) as cluster,
            Client(cluster) as client,
        ):
            yield client


def chunks(runs: Sequence[Run], size: int) -> list[list[Run]]:
    """``runs`` in consecutive tasks of ``size`` runs (the last one shorter)."""
    return [list(runs[i : i + size]) for i in range(0, len(runs), size)]


def default_chunk(n_runs: int, n_workers: int) -> int:
    """Runs per task: about 4 tasks per worker (balance), at most 8 runs a task (resume)."""
    return max(1, min(8, n_runs // max(1, 4 * n_workers)))


@contextmanager
def _progress(enabled: bool, label: str, total: int, done: int) -> Iterator[Callable[[int], None]]:
    if not enabled:
        yield lambda k: None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
    ) as prog:
        task = prog.add_task(label, total=total, completed=done)
        yield lambda k: prog.advance(task, k)


def run_batch(
    fn: Callable[..., dict[str, Any]],
    runs: Sequence[Run],
    *,
    batch: str,
    engine: str = "dask",
    scheduler: str | None = None,
    workers: int | None = None,
    runs_per_task: int | None = None,
    retries: int = 2,
    results: ResultsTable | None = None,
    progress: bool = False,
    failed: Callable[[dict[str, Any]], bool] = default_failed,
    score: Callable[[dict[str, Any]], float] = default_score,
    on_done: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every run of ``runs`` not already in ``results``; rows in the order of ``runs``.

    Parameters
    ----------
    fn
        A module-level function (workers import it by name): ``fn(*run.args) -> row``.
    runs
        The batch; run ids must be unique.
    batch
        The command's name, stored with every row.
    engine
        ``dask``, ``process`` or ``inline`` (see the module's docstring).
    scheduler
        ``tcp://HOST:PORT`` of an existing Dask scheduler (``dask`` only).
    workers
        Worker processes of the embedded cluster or the pool (default: one per core).
    runs_per_task
        Runs a task holds (default :func:`default_chunk`).
    retries
        Reruns of a task that raised (``dask``).
    results
        The table finished runs are appended to (and read from, to skip them).
    progress
        A progress bar over runs on stderr.
    failed, score
        Whether a row failed, and how close it came (the table's ``failed`` and ``score``).
    on_done
        Called with (runs done, runs in the batch) after every finished task.

    Returns
    -------
    list of dict
        Each run's row, with ``run_id`` added.
    """
    if engine not in ENGINES:
        raise HilInitializationError(f"--engine {engine!r}: unknown (known: {', '.join(ENGINES)})")
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        raise HilInitializationError(f"batch {batch}: {len(ids) - len(set(ids))} duplicate run ids")
    stored: dict[str, dict[str, Any]] = {}
    if results is not None:
        stored = {rec["run_id"]: rec["row"] for rec in results.rows() if rec["run_id"] in ids}
    todo = [r for r in runs if r.run_id not in stored]
    by_id = {r.run_id: r for r in runs}
    got: dict[str, dict[str, Any]] = dict(stored)

    def finish(done: list[tuple[str, dict[str, Any], float]]) -> None:
        for rid, row, _ in done:
            got[rid] = row
        if results is not None:
            results.append(
                Finished(
                    rid,
                    batch,
                    by_id[rid].label,
                    by_id[rid].seed,
                    row,
                    failed(row),
                    score(row),
                    wall,
                )
                for rid, row, wall in done
            )
        bar(len(done))
        if on_done is not None:
            on_done(len(got), len(runs))

    n_workers = workers or os.cpu_count() or 1
    size = runs_per_task or default_chunk(len(todo), n_workers)
    tasks = chunks(todo, size)
    with _progress(progress, batch, len(runs), len(stored)) as bar:
        if not todo:
            pass
        elif engine == "inline":
            for t in tasks:
                finish(_run_chunk(fn, t))
        elif engine == "process":
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=n_workers) as ex:
                futs = [ex.submit(_run_chunk, fn, t) for t in tasks]
                for f in as_completed(futs):
                    finish(f.result())
        else:
            from distributed import as_completed as dask_completed

            with dask_client(scheduler, workers) as client:
                futs = [
                    client.submit(
                        _run_chunk,
                        fn,
                        t,
                        key=f"{batch}-{t[0].run_id}-{len(t)}",
                        retries=retries,
                        pure=False,
                    )
                    for t in tasks
                ]
                for f in dask_completed(futs):
                    finish(f.result())
    return [{**got[r.run_id], "run_id": r.run_id} for r in runs]
