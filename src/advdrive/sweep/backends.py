"""Where jobs run: a local process pool (the default; nothing to start) or Ray tasks on a cluster.

Both take a module-level function and a list of argument tuples and yield ``(index, outcome)`` as jobs
finish, in any order. An outcome is the function's return value, or a :class:`JobFailure` when it
raised or its worker died: one failed job never stops the others.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

RAY_MISSING = "Ray is not installed: pip install 'advdrive[ray]' (or pip install 'ray[default]')"


@dataclass(frozen=True)
class JobFailure:
    error: str  # "ValueError: ...", one line for reports
    traceback: str
    exception: BaseException | None = None  # the original, where it survived the trip back


class Backend(Protocol):
    def describe(self) -> str: ...

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple]) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


def call_safely(fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, or a JobFailure with the traceback formatted where it happened."""
    try:
        return fn(*args)
    except Exception as err:  # a job's failure is data; Ctrl-C (BaseException) still stops the sweep
        return JobFailure(f"{type(err).__name__}: {err}", traceback.format_exc(), _picklable(err))


def _picklable(err: BaseException) -> BaseException | None:
    """The exception if it can travel back from a worker; else None, so its text still does."""
    try:
        pickle.dumps(err)
    except Exception:
        return None
    return err


def limit_threads() -> None:
    """One core per job: numba's and torch's thread pools would each take every core of the machine."""
    os.environ["NUMBA_NUM_THREADS"] = "1"
    import numba
    import torch

    numba.set_num_threads(1)  # numba is already imported (advdrive's package import), so its env var came late
    torch.set_num_threads(1)


def _failure_of(err: BaseException) -> JobFailure:
    return JobFailure(f"{type(err).__name__}: {err}", "".join(traceback.format_exception(err)), err)


class LocalBackend:
    """A pool of ``workers`` processes on this machine (default: one per core).

    Workers are spawned, not forked: a fork of a process whose torch or numba threads already run can
    deadlock. With one worker (or one job) the jobs run in this process, in order."""

    def __init__(self, workers: int | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)

    def describe(self) -> str:
        return f"local, {self.workers} worker{'s' if self.workers > 1 else ''}"

    def in_process(self, n_jobs: int) -> bool:
        return self.workers == 1 or n_jobs <= 1

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        if self.in_process(len(jobs)):
            for i, args in enumerate(jobs):
                yield i, call_safely(fn, *args)
            return
        pool = ProcessPoolExecutor(max_workers=min(self.workers, len(jobs)),
                                   mp_context=multiprocessing.get_context("spawn"), initializer=limit_threads)
        try:
            futures = {pool.submit(call_safely, fn, *args): i for i, args in enumerate(jobs)}
            for future in as_completed(futures):
                yield futures[future], _outcome(future)
        finally:  # also on Ctrl-C or an abandoned iterator: start nothing new, let running jobs end
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


def _outcome(future: Future) -> Any:
    try:
        return future.result()
    except Exception as err:  # the worker died (BrokenProcessPool) or the result could not be pickled
        return _failure_of(err)


class RayBackend:
    """Ray tasks of one CPU each, on the cluster at ``address`` (else ``RAY_ADDRESS``), else on a
    Ray instance started here with ``num_cpus`` CPUs. An already initialised Ray is used as it is."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ValueError(RAY_MISSING) from None
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            address = address or os.environ.get("RAY_ADDRESS")
            try:
                if address:
                    ray.init(address=address)
                else:  # "local": a fresh instance even when `ray start` left one running on this machine
                    ray.init(address="local", num_cpus=num_cpus, include_dashboard=False)
            except ConnectionError as err:
                raise ValueError(f"cannot reach the Ray cluster at {address}: {err}") from None
            self.started = True

    def describe(self) -> str:
        cpus = int(self.ray.cluster_resources().get("CPU", 0))
        nodes = sum(1 for node in self.ray.nodes() if node.get("Alive"))
        return f"ray, {nodes} node(s), {cpus} CPUs"

    def run(self, fn: Callable[..., Any], jobs: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        task = self.ray.remote(num_cpus=1)(_ray_task)
        refs = {task.remote(fn, *args): i for i, args in enumerate(jobs)}
        pending = list(refs)
        try:
            while pending:
                done, pending = self.ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        outcome = self.ray.get(ref)
                    except Exception as err:  # the task's worker or node died (after Ray's own retries)
                        outcome = _failure_of(err)
                    yield refs[ref], outcome
        finally:
            for ref in pending:  # Ctrl-C or an abandoned iterator: do not leave jobs queued on the cluster
                self.ray.cancel(ref)

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def _ray_task(fn: Callable[..., Any], *args: Any) -> Any:
    limit_threads()
    return call_safely(fn, *args)


def make_backend(*, ray: bool = False, address: str | None = None, workers: int | None = None) -> Backend:
    if address and not ray:
        raise ValueError("--address is the Ray cluster to run on: it goes with --ray")
    return RayBackend(address, workers) if ray else LocalBackend(workers)
