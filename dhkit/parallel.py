"""The one way dhkit runs work in parallel: tasks on Dask distributed (studies, grid-report, bench).

It sits below both its users: ``dhkit.reports`` (grid, bench) and ``dhkit.sweeps`` (the study runner)
import it, and it imports neither, so the two packages do not import each other in a cycle.

:class:`Executor` opens a ``LocalCluster`` of worker processes on this machine (one thread each: the
solvers are numpy-bound and hold the GIL), or connects to a running ``dask scheduler`` with its
``dask worker`` processes. Tasks are module-level functions (workers import them from dhkit) with
plain arguments. Dask retries a task whose worker died on another worker; a result is handed back
once per task key.

Ctrl-C: the local workers are killed at once (their tasks are pure; nothing of them is kept) and the
cluster is closed with a short timeout, so a command stops within about a second. Tasks already
sent to an external cluster are cancelled.
"""

from __future__ import annotations

import logging
import os
import signal
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from dhkit.errors import DHKitError

CONNECT_TIMEOUT = 10.0  # [s] to reach an external scheduler
CLOSE_TIMEOUT = 0.3  # [s] to close a cluster after an interrupt (its workers are killed first)
CACHE_SIZE = 8  # objects kept per worker process by worker_cache()


class ExecutorError(DHKitError):
    """The parallel engine cannot start, or a scheduler cannot be reached."""


@dataclass(frozen=True)
class Done:
    """One finished task: ``index`` into the submitted items, its ``result`` or its ``error`` (text)."""

    index: int
    result: Any = None
    error: str | None = None


def default_workers() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


class Executor:
    """Dask distributed as a context manager: ``with Executor(workers=2) as ex: for d in ex.map(f, items)``.

    ``workers``: local worker processes (default: one per core); ``scheduler``: ``tcp://HOST:PORT`` of
    an external scheduler instead (``workers`` is then ignored: the cluster has the workers its user
    started).
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ExecutorError(f"workers must be an integer >= 1; got {workers!r}")
        if scheduler is not None and not (isinstance(scheduler, str) and "://" in scheduler):
            raise ExecutorError(f"scheduler must be an address like tcp://127.0.0.1:8786; got {scheduler!r}")
        self.workers = workers or default_workers()
        self.scheduler = scheduler
        self.cluster = None
        self.client = None
        self._submitted: list = []  # the futures of the last map(), cancelled on an interrupt

    # ---- lifetime -----------------------------------------------------------------------------------
    def __enter__(self) -> Executor:
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                self.client = Client(self.scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as exc:
                raise ExecutorError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}") from None
            try:
                self.client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
            except TimeoutError:
                self._close(fast=True)
                raise ExecutorError(
                    f"the Dask scheduler at {self.scheduler} has no workers after {CONNECT_TIMEOUT:g} s: "
                    f"start some with 'dask worker {self.scheduler}'"
                ) from None
            return self
        try:
            self.cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                scheduler_port=0,  # ephemeral ports only
                dashboard_address=None,
                # the scheduler's HTTP routes (health, metrics) bind 8787 unless told otherwise: an ephemeral port
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                silence_logs=logging.ERROR,
                memory_limit=0,
            )
            self.client = Client(self.cluster)
        except BaseException:  # Ctrl-C while the cluster starts, too: close what started, at once
            self._close(fast=True)
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self._close(fast=exc_type is not None)

    def _close(self, fast: bool) -> None:
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        if fast and cluster is not None:
            self._kill_local_workers(cluster)
        if client is not None:
            try:
                if fast and cluster is None and self._submitted:  # an external cluster: drop our queued tasks
                    client.cancel([f for f in self._submitted if not f.done()])
                client.close(timeout=CLOSE_TIMEOUT if fast else None)
            except Exception:  # closing after an interrupt: the engine may already be half gone
                if not fast:
                    raise
        if cluster is not None:
            try:
                cluster.close(timeout=CLOSE_TIMEOUT if fast else None)
            except Exception:
                if not fast:
                    raise
            if fast:
                # distributed's atexit hook would close a cluster that did not finish closing within
                # CLOSE_TIMEOUT again, waiting up to 10 s: its workers are killed already, and its
                # scheduler lives in this process, so it ends with it.
                cluster.shutdown_on_close = False

    @staticmethod
    def _kill_local_workers(cluster) -> None:
        # the workers' own logs would report the kill as an error: it is on purpose
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
        for nanny in list(getattr(cluster, "workers", {}).values()):
            nanny.auto_restart = False
            pid = getattr(getattr(getattr(nanny, "process", None), "process", None), "pid", None)
            if pid:
                try:
                    os.kill(pid, signal.SIGKILL)
                except OSError:
                    pass

    # ---- work ---------------------------------------------------------------------------------------
    def worker_pids(self) -> list[int]:
        """The process ids of the workers (tests kill one)."""
        return sorted(self.client.run(os.getpid).values())

    def map(self, fn: Callable, items: Iterable, *, keys: Iterable[str] | None = None) -> Iterator[Done]:
        """Run ``fn(item)`` for every item; yield a :class:`Done` per item as each finishes (any order).

        ``keys``: one stable name per item (a cell's hash): Dask computes a key once even when it is
        submitted twice. A task that raises is reported with its error text, the others go on.
        """
        from distributed import as_completed

        if self.client is None:
            raise ExecutorError("the executor is not open: use it in a 'with' block")
        items = list(items)
        names = list(keys) if keys is not None else None
        futures = {}
        for i, item in enumerate(items):
            kwargs = {"key": f"{getattr(fn, '__name__', 'task')}-{names[i]}"} if names is not None else {"pure": False}
            futures[self.client.submit(fn, item, **kwargs)] = i
        self._submitted = list(futures)
        try:
            for future in as_completed(list(futures)):
                index = futures[future]
                if future.status == "error":
                    exc = future.exception()
                    yield Done(index, error=f"{type(exc).__name__}: {exc}")
                else:
                    yield Done(index, result=future.result())
                future.release()
        except GeneratorExit:  # the caller stopped early: the rest is not wanted (on Ctrl-C, closing does it)
            pending = [f for f in futures if not f.done()]
            if pending and self.client is not None:
                self.client.cancel(pending)
            raise


def run_parallel(fn: Callable, items: list, *, jobs: int, progress: Callable[[int, Any], None] | None = None) -> list:
    """``[fn(item) for item in items]``, on ``jobs`` local Dask workers when ``jobs > 1``, in this process else.

    Results are returned in the items' order; ``progress(index, result)`` is called as each finishes.
    An error in a task is raised here (after the cluster is closed).
    """
    if jobs <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(fn(item))
            if progress:
                progress(i, out[-1])
        return out
    results: list = [None] * len(items)
    with Executor(workers=jobs) as ex:
        for done in ex.map(fn, items):
            if done.error is not None:
                raise ExecutorError(f"a parallel task failed: {done.error}")
            results[done.index] = done.result
            if progress:
                progress(done.index, done.result)
    return results


def worker_cache(key, factory: Callable[[], Any]) -> Any:
    """An object built once per worker process and ``key`` (a loaded robot, a prepared solver).

    Workers keep expensive set-up (a robot's workspace, a solver's tables) between tasks; callers
    reset what a task must not inherit (a solver's RNG and warm-start state).
    """
    cache = _CACHE
    if key in cache:
        cache[key] = cache.pop(key)  # most recently used last
        return cache[key]
    value = factory()
    cache[key] = value
    while len(cache) > CACHE_SIZE:
        cache.pop(next(iter(cache)))
    return value


# The per-process store of worker_cache(): only ever read and written inside that function, by the
# process's own tasks (one thread per worker), never shared or sent anywhere.
_CACHE: dict = {}
