"""Batches of runs: one engine on Dask distributed (or one process), run ids, seeds, results.

``engine`` runs a batch (an embedded ``LocalCluster``, an existing scheduler, a process
pool or this process), ``ids`` derives run ids and per-run seeds, ``results`` is the
Parquet table every finished run is appended to.
"""
