"""Robustness studies at scale: plans of runs, executors (local pool, Dask), a resumable store, maps."""
