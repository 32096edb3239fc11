"""Executors for the runner's seam (:mod:`gear_harness.dispatch`): the cells on Dask distributed.

:func:`dask_executor` gives a ``concurrent.futures.Executor`` whose calls run on Dask workers: on a
``LocalCluster`` on loopback, or on the cluster of an existing scheduler. Nothing else changes: each cell
still runs in a child process of the process that runs it (here a worker), with its limits and its kill on
time-out, and its row comes back to the client, which stores it as the cell finishes.

Two things make Dask fit the runner:

1. Dask worker processes are daemonic by default, and a daemonic process may not start children. The
   cluster made here starts its workers with ``distributed.worker.daemon: False`` (the configuration stays
   set while the cluster lives, for the workers the nanny restarts); the workers of an existing cluster are
   checked on connecting, and must have been started so (``DASK_DISTRIBUTED__WORKER__DAEMON=False``).
2. A cell whose worker is lost (killed, its machine gone) after Dask's own retries
   (``distributed.scheduler.allowed-failures``) ends as :class:`gear_harness.dispatch.CellLost`: its row is
   *interrupted*, and a resumed run runs it again.

The cluster is started (or the scheduler connected to) at the first submitted cell, so that a run with
nothing to do starts none. Each worker process imports what a cell imports (the registry's methods and problems,
the metrics, the store) before it forks its first cell's child (:func:`warm_worker`): otherwise every child
imports them anew, about 0.3 s a cell here (results/benchmarks/executors.md).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import threading
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import CancelledError, Executor, Future
from typing import Any

from .dispatch import CellLost

#: how to install what this module needs
INSTALL_HINT = "pip install 'gear-harness[distributed]'"
#: seconds to wait for an existing scheduler to answer
CONNECT_TIMEOUT = 30.0
#: the Dask configuration of the cluster's lifetime (see the module docstring)
WORKER_CONFIG = {"distributed.worker.daemon": False}


#: whether this process has imported what a cell imports (:func:`warm_worker`)
_WARM = False


def warm_worker() -> None:
    """Import, once per process, the modules a cell's child imports: every registered method and problem (the
    plugins' entry points included), the metrics, references, fingerprints and the store. A worker's children
    then inherit them through the fork instead of importing them each, which is most of a short cell's cost on
    a worker (the client process has them already: it built the matrix). A plugin that fails to load is an
    :class:`~gear_harness.registry.Unavailable` entry, as anywhere, so this never raises for one."""
    global _WARM
    if _WARM:
        return
    from . import fingerprint, metrics, references, store  # noqa: F401 - imported for the children to inherit
    from .registry import methods, problems

    methods()
    problems()
    _WARM = True


def _on_worker(fn: Callable, /, *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` on a worker, after :func:`warm_worker`."""
    warm_worker()
    return fn(*args, **kwargs)


class ExecutorUnavailable(RuntimeError):
    """The executor cannot be made here: Dask is not installed, or the cluster cannot run cells."""


def _daemonic() -> bool:
    """Whether the calling process is daemonic (run on each worker of an existing cluster)."""
    return bool(multiprocessing.current_process().daemon)


class DaskExecutor(Executor):
    """Runs each submitted call as a Dask task (``pure=False``: a cell submitted again runs again); the
    futures it returns are ``concurrent.futures`` ones, so ``concurrent.futures.wait`` works on them. A
    call whose worker was lost fails with :class:`gear_harness.dispatch.CellLost`.

    ``scheduler``: the address of an existing scheduler, or ``None`` for a ``LocalCluster`` of ``jobs``
    worker processes with one thread each, on 127.0.0.1. Started at the first :meth:`submit`."""

    def __init__(self, scheduler: str | None, jobs: int) -> None:
        self.scheduler = scheduler
        self.jobs = jobs
        self.client = None
        self._cluster = None
        self._executor: Executor | None = None
        self._lock = threading.Lock()

    def _start(self) -> Executor:
        with self._lock:
            if self._executor is None:
                import distributed

                if self.scheduler is None:
                    with warnings.catch_warnings():  # no dashboard, but its HTTP server says when 8787 is taken
                        warnings.filterwarnings("ignore", message="Port .* is already in use")
                        self._cluster = distributed.LocalCluster(
                            n_workers=self.jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None, silence_logs=logging.ERROR)
                    self.client = distributed.Client(self._cluster)
                else:
                    try:
                        self.client = distributed.Client(self.scheduler, timeout=CONNECT_TIMEOUT)
                    except (OSError, TimeoutError, ValueError) as exc:
                        raise ExecutorUnavailable(f"cannot connect to the Dask scheduler {self.scheduler!r}: "
                                                  f"{type(exc).__name__}: {exc}") from None
                    self._check_workers()
                self._executor = self.client.get_executor(pure=False)
            return self._executor

    def _check_workers(self) -> None:
        """The existing cluster has workers, and they may start the cells' child processes."""
        if not self.client.scheduler_info().get("workers"):
            self._close()
            raise ExecutorUnavailable(f"the Dask scheduler {self.scheduler!r} has no workers: start some "
                                      f"(`dask worker {self.scheduler}`)")
        daemonic = sorted(address for address, is_daemonic in self.client.run(_daemonic).items() if is_daemonic)
        if daemonic:
            self._close()
            raise ExecutorUnavailable(
                f"the Dask workers {', '.join(daemonic)} are daemonic processes, which may not start the child "
                "process each cell runs in: start the workers with DASK_DISTRIBUTED__WORKER__DAEMON=False")

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        inner = self._start().submit(_on_worker, fn, *args, **kwargs)
        outer: Future = Future()

        def forward(done: Future) -> None:
            if outer.cancelled():
                return
            if done.cancelled():
                outer.set_exception(CellLost("the cell was cancelled by the Dask cluster"))
                return
            exc = done.exception()
            if exc is None:
                outer.set_result(done.result())
            elif _lost(exc):
                outer.set_exception(CellLost(f"the Dask worker running the cell was lost ({type(exc).__name__}: "
                                             f"{exc})"))
            else:
                outer.set_exception(exc)

        def cancel_inner(future: Future) -> None:
            if future.cancelled():
                inner.cancel()

        outer.add_done_callback(cancel_inner)
        inner.add_done_callback(forward)
        return outer

    def _close(self) -> None:
        for part in (self.client, self._cluster):
            if part is not None:
                with contextlib.suppress(Exception):  # closing is best effort: the rows are stored already
                    part.close()
        self.client = self._cluster = self._executor = None

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            if self._executor is not None:
                self._executor.shutdown(wait=wait and not cancel_futures)
            self._close()


def _lost(exc: BaseException) -> bool:
    """Whether ``exc`` says the cell's worker (or the connection to the cluster) was lost, not the cell failed."""
    import distributed
    from distributed.comm import CommClosedError

    return isinstance(exc, (distributed.KilledWorker, CommClosedError, CancelledError))


def check_available() -> None:
    """:class:`ExecutorUnavailable`, naming the extra to install, when dask.distributed cannot be imported."""
    try:
        import dask  # noqa: F401
        import distributed  # noqa: F401
    except ImportError as exc:
        raise ExecutorUnavailable(f"the Dask executor needs dask.distributed, which is not installed here ({exc}); "
                                  f"install it with: {INSTALL_HINT}") from None


@contextlib.contextmanager
def dask_executor(scheduler: str | None, jobs: int) -> Iterator[DaskExecutor]:
    """A :class:`DaskExecutor` on the scheduler at ``scheduler`` (``None``: a ``LocalCluster`` of ``jobs``
    single-threaded worker processes on 127.0.0.1), shut down (with its cluster) on leaving the block.
    :class:`ExecutorUnavailable` when dask.distributed is not installed (the message names the extra)."""
    check_available()
    import dask

    executor = DaskExecutor(scheduler, jobs)
    with dask.config.set(WORKER_CONFIG):
        try:
            yield executor
        finally:
            executor.shutdown(wait=False, cancel_futures=True)
