"""Campaigns on a Ray cluster: the same digs as the process pool, on as many machines as it has.

`digloop.campaign.run_campaign` with ``engine="ray"`` hands its job here. Ray is an optional
dependency (``pip install ".[ray]"``); without it this module raises `RayUnavailable` with the
command to run. The cluster is a local one started for the campaign (``ray.init`` with
``workers`` CPUs) or an existing one at ``address`` (``ray.init(address=…)``, e.g.
``ray://head:10001`` or ``auto``); one started here is shut down afterwards.

What travels:

* to the workers, once: the job (scenario, machine, the controller configuration with its servo
  design, the run-log description), put in Ray's object store (``ray.put``) and shared by every
  task;
* per run: the seed out; its `DigSummary` and, where logs are kept, its run log as an Arrow
  table (≈ 1 MB per 10 s dig, zero-copy through the object store) back. The driver writes the
  log with the one writer (`runlog.write_run_log`), so the files are byte for byte the
  process pool's: determinism is per run (each dig is seeded by its own seed), not per worker.

Failures: a task whose worker dies (killed, out of memory, the node lost) is run again by Ray,
up to ``max_retries`` times (`MAX_RETRIES`); results are collected by seed as tasks finish, so
a retried run is neither lost nor counted twice. An exception inside a dig is a bug, not a
failure to retry: it propagates to the caller with its seed.

Towards 10⁶ runs: per run only a seed goes out and a summary (≈ 1 kB) comes back; the logs are
the volume (≈ 1 TB for 10⁶ digs). At that scale a worker should write its log to shared
storage (an object store bucket, keyed by seed) and return only the key, and the driver
should hold the summaries in a Parquet table rather than a list; `ray.wait` over a bounded
window of pending tasks keeps the driver's memory flat. Neither is needed on one machine.

`DIGLOOP_CHAOS_EXIT_ONCE`: a fault-injection hook for testing the failure handling. Set to a
file path before the cluster starts, the first task to run kills its worker process
(``os._exit``) after creating that file; Ray must then run the task again.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

MAX_RETRIES = 3
#: environment variable of the fault-injection hook (module docstring)
CHAOS_ENV = "DIGLOOP_CHAOS_EXIT_ONCE"


class RayUnavailable(RuntimeError):
    """Ray is not installed (the message says how to install it)."""


def _ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailable("ray is not installed: pip install \".[ray]\" (an optional extra of digloop)") from None
    return ray


def _dig(dig, job, seed: int):
    """One dig on a worker, ``dig(job, seed)``: ``(summary, run-log table or None)``."""
    marker = os.environ.get(CHAOS_ENV)
    if marker:
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass
        else:
            os.close(fd)
            os._exit(1)  # the worker dies mid-task, as a killed process does
    return dig(job, seed)


def run_on_ray(job, seeds: Sequence[int], dig: Callable, log_path: Callable, progress: Callable[[int], object] | None = None,
               workers: int | None = None, address: str | None = None) -> list:
    """Run ``job``'s digs, one per seed, as Ray tasks; the summaries in seed order (module
    docstring). ``dig(job, seed)`` runs one on a worker and returns ``(summary, run-log table or
    None)`` (`digloop.campaign.dig_one`); the driver writes each table to ``log_path(seed)`` as
    it arrives."""
    ray = _ray()
    from runlog import write_run_log

    started = False
    if not ray.is_initialized():
        kw = {"address": address} if address is not None else {"num_cpus": workers}
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False, **kw)
        started = True
    try:
        job_ref = ray.put(job)
        task = ray.remote(max_retries=MAX_RETRIES)(_dig)
        pending = {task.remote(dig, job_ref, seed): seed for seed in seeds}
        results: dict[int, object] = {}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                seed = pending.pop(ref)
                summary, table = ray.get(ref)
                if table is not None:
                    write_run_log(table, log_path(seed))
                results[seed] = summary
                if progress is not None:
                    progress(1)
        return [results[seed] for seed in seeds]
    finally:
        if started:
            ray.shutdown()


__all__ = ["CHAOS_ENV", "MAX_RETRIES", "RayUnavailable", "run_on_ray"]
