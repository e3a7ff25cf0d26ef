"""Batch throughput: Dask with two workers against one, and against the process pool.

One invocation measures, on the same batch of Monte Carlo runs (``--runs``, default 12, of
``examples/scenarios/montecarlo_short.yaml`` cut to 2.5 s with faults from 1.2 s):

* ``dask ×1``: a ``LocalCluster`` with one single-threaded worker process;
* ``dask ×2``: the same with two;
* ``process ×2``: the pre-Dask path, a ``ProcessPoolExecutor`` of two processes, one run per
  future (what ``campaign`` and ``gain-sweep`` did).

Each is repeated ``--repeats`` times (default 3) and the median wall time of the batch is
kept; clusters are started and warmed (one run per worker) before the clock starts, so the
numbers are throughput, not start-up (reported separately: ``cold start``). Prints the
ratios ``dask ×2 / dask ×1`` (target ≥ 1.7 on two cores) and ``dask ×2 / process ×2``
(target ≥ 0.9). A benchmark reports, it does not judge: exit 0 either way.

Usage::

    python benchmarks/batch_throughput.py [--runs N] [--repeats R] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _scenario(tmp: Path) -> Path:
    p = tmp / "bench_mc.yaml"
    p.write_text(
        f"extends: {ROOT / 'examples' / 'scenarios' / 'montecarlo_short.yaml'}\n"
        "name: bench_mc\nduration_s: 2.5\nuncertainty:\n  faults:\n"
        "    start_s: [1.2, 2.0]\n    duration_s: [0.05, 0.8]\n"
    )
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()

    import logging

    from distributed import LocalCluster

    import config
    from hil.batch.engine import run_batch
    from hil.faults.montecarlo import batch_runs, failed, run_sample

    with tempfile.TemporaryDirectory() as d:
        scn = config.load_file(_scenario(Path(d)))
    runs = batch_runs(scn, a.runs, 1)
    warm = batch_runs(scn, 2, 99)

    def batch(engine: str, **kw: object) -> float:
        t0 = time.perf_counter()
        run_batch(run_sample, runs, batch="bench", engine=engine, failed=failed, **kw)  # type: ignore[arg-type]
        return time.perf_counter() - t0

    out: dict[str, object] = {"runs": a.runs, "repeats": a.repeats, "cpus": os.cpu_count()}
    times: dict[str, list[float]] = {}
    cold: dict[str, float] = {}
    for n in (1, 2):
        t0 = time.perf_counter()
        with LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None, silence_logs=logging.ERROR,
        ) as cluster:  # fmt: skip
            addr = cluster.scheduler_address
            run_batch(run_sample, warm[:n], batch="warm", scheduler=addr, runs_per_task=1)
            cold[f"dask x{n}"] = time.perf_counter() - t0
            times[f"dask x{n}"] = [batch("dask", scheduler=addr) for _ in range(a.repeats)]
    times["process x2"] = [batch("process", workers=2, runs_per_task=1) for _ in range(a.repeats)]
    med = {k: statistics.median(v) for k, v in times.items()}
    r_workers = med["dask x1"] / med["dask x2"]
    r_pool = med["process x2"] / med["dask x2"]
    out |= {"wall_s": times, "median_s": med, "cold_start_s": cold,
            "dask2_over_dask1": r_workers, "dask2_over_process2": r_pool}  # fmt: skip
    for k, v in med.items():
        print(f"{k:12s} median {v:7.2f} s  ({a.runs / v:5.2f} runs/s)  all: "
              + ", ".join(f"{x:.2f}" for x in times[k]))  # fmt: skip
    for k, v in cold.items():
        print(f"{k:12s} cold start (cluster up, one run per worker) {v:.2f} s")
    print(f"dask x2 / dask x1   throughput ratio {r_workers:.2f}  (target >= 1.7 on 2 cores)")
    print(f"dask x2 / process x2 throughput ratio {r_pool:.2f}  (target >= 0.9)")
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
