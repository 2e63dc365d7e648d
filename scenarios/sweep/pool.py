"""The one pool that runs many episodes — ``forceu run`` (several episodes), ``compare``, ``collect`` and ``dagger``
— and the one progress bar they show.

Backends: ``serial`` (this process; 1 worker or 1 job), a ``spawn`` process pool, or Ray (``compare --backend
ray``). Why these choices:

* ``concurrent.futures.ProcessPoolExecutor``, not ``multiprocessing.Pool``: a worker that dies (a segfault in
  native code, the OOM killer) breaks the executor with an error instead of hanging the caller forever.
* ``spawn``, not ``fork``: a forked worker inherits the parent's PyBullet client table and whatever threads the
  parent runs (tqdm's monitor, Ray); spawned workers start clean.
* Worker set-up (:func:`worker_init`): the worker gets SIGKILL when its parent dies (Linux ``PR_SET_PDEATHSIG``), so
  no orphan keeps writing; Ctrl-C is left to the parent; one BLAS/OpenMP thread per worker (the pool is the
  parallelism).
* On an error or an interrupt the workers are killed at once; results already yielded stay the caller's.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
from typing import Any, Callable, Iterable, Iterator

from twin.errors import ForceuError
from twin.spec import UnknownNameError

BACKENDS = ("local", "ray")


class WorkerDied(ForceuError, RuntimeError):
    """A worker process died (a crash in native code or the OOM killer); what was finished before is kept."""


def worker_init() -> None:
    """Pool worker set-up: die with the parent, leave Ctrl-C to the parent, one BLAS/OpenMP thread."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def _call(fn: Callable[[Any], Any], job: Any) -> Any:
    return fn(job)


def _processes(fn: Callable, jobs: list, workers: int, ordered: bool) -> Iterator[Any]:
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    executor = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                                   initializer=worker_init)
    try:
        futures = [executor.submit(_call, fn, job) for job in jobs]
        for future in (futures if ordered else as_completed(futures)):
            yield future.result()
    except BrokenProcessPool as exc:
        raise WorkerDied(f"a worker process died ({exc}); what finished before is kept: rerun with --resume, or "
                         "with --workers 1 to see which episode crashes") from None
    finally:
        for process in list(getattr(executor, "_processes", {}).values()):
            if process.is_alive():
                process.kill()  # an interrupted run must not wait for the episodes still running
        executor.shutdown(wait=True, cancel_futures=True)


def _ray(fn: Callable, jobs: list, workers: int, address: str | None) -> Iterator[Any]:
    try:
        import ray
    except ImportError:
        raise ForceuError("--backend ray needs the ray package: pip install 'forceu-twin[ray]'") from None
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"include_dashboard": False, "configure_logging": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = workers
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ForceuError(f"cannot start or reach Ray at {address or 'a new local instance'}: {exc}") from None
    task = ray.remote(num_cpus=1, max_retries=0)(_call)
    pending = [task.remote(fn, job) for job in jobs]
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def map_jobs(fn: Callable[[Any], Any], jobs: Iterable[Any], workers: int = 1, backend: str = "local",
             address: str | None = None, ordered: bool = False) -> Iterator[Any]:
    """``fn(job)`` of every job, serially (1 worker or 1 job), in a spawn pool, or on Ray.

    Args:
        fn: a module-level function (it is pickled into the workers).
        ordered: yield in the jobs' order (else in completion order; Ray is always in completion order).

    Raises:
        twin.spec.UnknownNameError: an unknown backend. WorkerDied: a worker process died.
    """
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, BACKENDS)
    jobs = list(jobs)
    if not jobs:
        return iter(())
    if backend == "ray":
        return _ray(fn, jobs, workers, address)
    if workers <= 1 or len(jobs) == 1:
        return (fn(job) for job in jobs)
    return _processes(fn, jobs, workers, ordered)


def progress_bar(total: int, initial: int = 0, desc: str = "episodes", enabled: bool = True,
                 successes: int | None = None):
    """The progress bar of many episodes on stderr (tqdm), or None when disabled; with ``successes`` its postfix
    counts them (update with ``bar.set_postfix_str``)."""
    if not enabled:
        return None
    from tqdm import tqdm

    bar = tqdm(total=total, initial=initial, desc=desc, unit="ep", dynamic_ncols=True, smoothing=0.1,
               bar_format="{desc} {n_fmt}/{total_fmt} |{bar}| {elapsed} elapsed, {remaining} left{postfix}")
    if successes is not None:
        bar.set_postfix_str(f"successes {successes}/{initial}", refresh=False)
    return bar
