"""Sweep backends: serial, local worker processes, or Ray tasks — same runs, same results.

Why: a run is a pure function (`flight.run_flight`), so the backend only decides where it
executes. Local: `concurrent.futures.ProcessPoolExecutor` (the default; `workers=1` runs in
this process; with more, the first run flies here and warm workers are forked for the rest).
Ray: each run is a `ray.remote` task, results gathered with `ray.wait` (which also drives the
progress callback); Ray does the scheduling, there is no home-made one. Ray is imported only
when asked for.

`ray` address: "local" starts a private Ray instance on this machine (num_cpus = workers, no
dashboard) and shuts it down afterwards; "auto" or "HOST:PORT" / "ray://..." connect to an
existing cluster (Ray's own meaning of the address; every node needs quadsitl installed).
If Ray is already initialised in this process, that session is used and left running.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from gcs.sweep.flight import RunResult, run_flight
from gcs.sweep.spec import RunSpec, SweepSpec

#: progress(done, total, result) after each finished run
Progress = Callable[[int, int, RunResult], None]


class BackendError(RuntimeError):
    """The requested backend cannot run (Ray missing or unreachable, bad worker count)."""


def default_workers() -> int:
    """Worker processes to use by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_sweep(
    spec: SweepSpec | Sequence[RunSpec],
    *,
    workers: int | None = None,
    ray: str | None = None,
    progress: Progress | None = None,
) -> list[RunResult]:
    """Fly every run of `spec` and return the results ordered by run_id.

    `workers`: processes (local) or CPUs for a "local" Ray instance; default: all CPUs.
    `ray`: None = local processes; "local", "auto" or a cluster address = Ray tasks.
    `progress`: called after each run finishes (silent when None).
    """
    runs = list(spec.runs() if isinstance(spec, SweepSpec) else spec)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise BackendError(f"workers must be an integer >= 1, got {workers!r}")
    if ray is not None:
        results = _run_ray(runs, ray, workers, progress)
    else:
        results = _run_local(runs, workers or default_workers(), progress)
    return sorted(results, key=lambda r: r.run_id)


def _run_local(runs: list[RunSpec], workers: int, progress: Progress | None) -> list[RunResult]:
    total = len(runs)
    if workers == 1 or total <= 1:
        out = []
        for run in runs:
            out.append(run_flight(run))
            if progress is not None:
                progress(len(out), total, out[-1])
        return out
    # The first run flies here: it warms this process (imports, numba caches, airframes), so
    # forked workers start warm instead of each paying ~1 CPU s to get there. Fork only while
    # this process has a single thread (a fork copies locks held by other threads);
    # otherwise forkserver, whose server process imports the flight code once.
    out = [run_flight(runs[0])]
    if progress is not None:
        progress(1, total, out[0])
    if threading.active_count() == 1:
        ctx = multiprocessing.get_context("fork")
    else:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["gcs.sweep.flight"])
    with ProcessPoolExecutor(max_workers=min(workers, total - 1), mp_context=ctx) as pool:
        pending = {pool.submit(run_flight, run) for run in runs[1:]}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                out.append(fut.result())
                if progress is not None:
                    progress(len(out), total, out[-1])
    return out


def _run_ray(
    runs: list[RunSpec], address: str, workers: int | None, progress: Progress | None
) -> list[RunResult]:
    try:
        import ray
    except ImportError:
        raise BackendError(
            "Ray is not installed: pip install 'quadsitl[sweep]' (or pip install ray)"
        ) from None
    started = False
    if not ray.is_initialized():
        try:
            if address == "local":
                ray.init(
                    num_cpus=workers or default_workers(),
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
            else:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise BackendError(f"cannot start or reach Ray at {address!r}: {exc}") from None
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_flight)
        pending = [task.remote(run) for run in runs]
        total = len(runs)
        out: list[RunResult] = []
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                out.append(ray.get(ref))
                if progress is not None:
                    progress(len(out), total, out[-1])
        return out
    finally:
        if started:
            ray.shutdown()
