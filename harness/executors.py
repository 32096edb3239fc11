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
nothing to do starts none. An existing scheduler is checked first, when the executor is made (before a run
stores anything): its address, then that it answers Dask's handshake within a time-out
(:func:`probe_scheduler`; Dask's own connect time-out does not bound the handshake, so a server that accepts
the connection and says nothing would hang the client, and one that speaks another protocol makes it allocate
what its first bytes say). Every way it cannot be used is a :class:`SchedulerUnavailable` naming it.

Each worker process imports what a cell imports (the registry's methods and problems, the metrics, the store)
before it forks its first cell's child (:func:`warm_worker`): otherwise every child imports them anew, about 0.3 s
a cell here (results/benchmarks/executors.md).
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
#: seconds an existing scheduler has to answer (its connection and Dask's handshake), unless told otherwise
CONNECT_TIMEOUT = 30.0
#: the address schemes whose location is host:port
_HOST_PORT_SCHEMES = ("tcp", "tls", "ws", "wss")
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


class SchedulerUnavailable(ExecutorUnavailable):
    """The scheduler of ``--scheduler`` cannot be used: a malformed address, nothing listening, a server that does
    not answer Dask's handshake in time or speaks another protocol, no workers, daemonic workers. The message
    names the address; ``exit_code`` 2: another address (or a working scheduler) fixes it."""

    exit_code = 2


def check_address(address: str) -> str:
    """``address`` as Dask writes it (``tcp://`` when no scheme is given); :class:`SchedulerUnavailable` naming it
    and what is allowed when it is not one: an unknown scheme, a host:port without a host or with a port that is
    not 1 to 65535."""
    from distributed.comm.addressing import parse_address, parse_host_port, unparse_address
    from distributed.comm.registry import get_backend

    allowed = "allowed: a Dask scheduler's address such as tcp://host:8786"
    if not isinstance(address, str) or not address.strip() or any(char.isspace() for char in address):
        raise SchedulerUnavailable(f"scheduler={address!r} is not an address; {allowed}")
    try:
        scheme, location = parse_address(address)
        get_backend(scheme)
        host_port = parse_host_port(location) if scheme in _HOST_PORT_SCHEMES else None
    except (ValueError, TypeError) as exc:
        raise SchedulerUnavailable(f"scheduler={address!r} is not an address ({exc}); {allowed}") from None
    if host_port is not None:
        host, port = host_port
        if not host:
            raise SchedulerUnavailable(f"scheduler={address!r} names no host; {allowed}")
        if not 1 <= port <= 65535:
            raise SchedulerUnavailable(f"scheduler={address!r}: port {port} is not 1 to 65535; {allowed}")
    return unparse_address(scheme, location)


def check_timeout(timeout: float) -> float:
    """``timeout`` (seconds a scheduler has to answer), when it is a finite number > 0; ``ValueError`` otherwise."""
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not 0 < timeout < float("inf"):
        raise ValueError(f"scheduler-timeout={timeout!r} is not allowed: give the seconds a Dask scheduler has to "
                         "answer, a finite number > 0")
    return float(timeout)


def probe_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Check, within ``timeout`` seconds in all, that a Dask scheduler answers at ``address`` (checked by
    :func:`check_address`): for a host:port address, that the host resolves and accepts a connection (a refused
    one fails at once), then that the server completes Dask's handshake. :class:`SchedulerUnavailable` naming the
    address and what happened otherwise: nothing listening, no answer within the time-out (a server that accepts
    the connection and says nothing), or another protocol. The check runs on an event loop of its own in a
    thread of its own, abandoned when the time is up, so that nothing it waits on can outlast ``timeout``."""
    address = check_address(address)
    timeout = check_timeout(timeout)
    if address.startswith("inproc://"):  # a scheduler in this process (its own event loop): nothing to wait for
        return
    outcome: dict[str, BaseException | None] = {}
    stage = ["connecting"]  # then "handshake", once a TCP connection is accepted (tcp:// only)

    def probe() -> None:
        import asyncio

        try:
            asyncio.run(asyncio.wait_for(_handshake(address, timeout, stage), timeout))
        except BaseException as exc:  # noqa: BLE001 - everything is reported to the caller
            outcome["error"] = exc
        else:
            outcome["error"] = None

    thread = threading.Thread(target=probe, name="gear-harness-probe-scheduler", daemon=True)
    thread.start()
    thread.join(timeout + 1.0)  # the probe's own time-out ends it first; this is in case it cannot
    if "error" not in outcome:
        raise SchedulerUnavailable(_no_answer(address, timeout, stage[0]))
    exc = outcome["error"]
    if exc is None:
        return
    if isinstance(exc, SchedulerUnavailable):
        raise exc
    import asyncio

    if isinstance(exc, (TimeoutError, asyncio.TimeoutError)):
        raise SchedulerUnavailable(_no_answer(address, timeout, stage[0]))
    if isinstance(exc, OSError):
        raise SchedulerUnavailable(f"cannot connect to the Dask scheduler {address!r} within {timeout:g} s "
                                   f"({exc.strerror or exc}); check the address and that the scheduler runs "
                                   "(--scheduler-timeout to wait longer)")
    # another protocol's first bytes, read as the length of a Dask frame, ask for exabytes: a MemoryError
    why = ("its first bytes are not a Dask message" if isinstance(exc, MemoryError)
           else f"its handshake failed: {type(exc).__name__}: {str(exc)[:200]}")
    raise SchedulerUnavailable(f"the server at {address!r} does not speak Dask's protocol ({why}); give the "
                               "address of a Dask scheduler")


def _no_answer(address: str, timeout: float, stage: str) -> str:
    """What a time-out at ``stage`` of :func:`_handshake` means for ``address``."""
    if stage == "handshake":
        return (f"the server at {address!r} accepted the connection but did not answer Dask's handshake within "
                f"{timeout:g} s: it is not a Dask scheduler, or one that does not respond; give the address of a "
                "working Dask scheduler, or --scheduler-timeout to wait longer")
    return (f"the Dask scheduler {address!r} did not answer within {timeout:g} s (connecting, then Dask's "
            "handshake); check the address and that the scheduler runs, or give --scheduler-timeout to wait longer")


async def _handshake(address: str, timeout: float, stage: list[str]) -> None:
    """Connect to ``address`` and complete Dask's handshake (the caller bounds the time); ``stage[0]`` becomes
    ``"handshake"`` once a tcp:// server has accepted the connection."""
    import asyncio
    import socket

    from distributed.comm import connect
    from distributed.comm.addressing import parse_address, parse_host_port

    scheme, location = parse_address(address)
    if scheme == "tcp":
        host, port = parse_host_port(location)
        try:
            await asyncio.get_running_loop().getaddrinfo(host, port, type=socket.SOCK_STREAM)
        except socket.gaierror as exc:
            raise SchedulerUnavailable(f"cannot connect to the Dask scheduler {address!r}: its host {host!r} is "
                                       f"not known ({exc.strerror or exc}); check the address") from None
        try:
            _, writer = await asyncio.open_connection(host, port)
        except ConnectionRefusedError:
            raise SchedulerUnavailable(f"cannot connect to the Dask scheduler {address!r}: the connection was "
                                       "refused (nothing listens there); check the address and that the scheduler "
                                       "runs") from None
        writer.close()
        stage[0] = "handshake"
    comm = await connect(address, timeout=timeout)
    await comm.close()


def _daemonic() -> bool:
    """Whether the calling process is daemonic (run on each worker of an existing cluster)."""
    return bool(multiprocessing.current_process().daemon)


class DaskExecutor(Executor):
    """Runs each submitted call as a Dask task (``pure=False``: a cell submitted again runs again); the
    futures it returns are ``concurrent.futures`` ones, so ``concurrent.futures.wait`` works on them. A
    call whose worker was lost fails with :class:`gear_harness.dispatch.CellLost`.

    ``scheduler``: the address of an existing scheduler, or ``None`` for a ``LocalCluster`` of ``jobs``
    worker processes with one thread each, on 127.0.0.1. Started at the first :meth:`submit`; ``timeout``:
    seconds the scheduler has to answer then (:func:`probe_scheduler`, then the client's own connection), a
    :class:`SchedulerUnavailable` when it does not."""

    def __init__(self, scheduler: str | None, jobs: int, timeout: float = CONNECT_TIMEOUT) -> None:
        self.scheduler = scheduler
        self.jobs = jobs
        self.timeout = check_timeout(timeout)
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
                    # the client's connection does not bound the handshake: checked within the time-out first
                    probe_scheduler(self.scheduler, self.timeout)
                    try:
                        self.client = distributed.Client(self.scheduler, timeout=self.timeout)
                    except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError, MemoryError …
                        raise SchedulerUnavailable(f"cannot connect to the Dask scheduler {self.scheduler!r}: "
                                                   f"{type(exc).__name__}: {str(exc)[:200]}") from None
                    self._check_workers()
                self._executor = self.client.get_executor(pure=False)
            return self._executor

    def _check_workers(self) -> None:
        """The existing cluster has workers, and they may start the cells' child processes."""
        if not self.client.scheduler_info().get("workers"):
            self._close()
            raise SchedulerUnavailable(f"the Dask scheduler {self.scheduler!r} has no workers: start some "
                                       f"(`dask worker {self.scheduler}`)")
        daemonic = sorted(address for address, is_daemonic in self.client.run(_daemonic).items() if is_daemonic)
        if daemonic:
            self._close()
            raise SchedulerUnavailable(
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
def dask_executor(scheduler: str | None, jobs: int, timeout: float = CONNECT_TIMEOUT) -> Iterator[DaskExecutor]:
    """A :class:`DaskExecutor` on the scheduler at ``scheduler`` (``None``: a ``LocalCluster`` of ``jobs``
    single-threaded worker processes on 127.0.0.1), shut down (with its cluster) on leaving the block.
    :class:`ExecutorUnavailable` when dask.distributed is not installed (the message names the extra); an
    existing scheduler is checked before the block begins (:func:`probe_scheduler`, within ``timeout``
    seconds): :class:`SchedulerUnavailable` when it cannot be used."""
    check_available()
    import dask

    timeout = check_timeout(timeout)
    if scheduler is not None:
        scheduler = check_address(scheduler)
        probe_scheduler(scheduler, timeout)
    executor = DaskExecutor(scheduler, jobs, timeout)
    with dask.config.set(WORKER_CONFIG):
        try:
            yield executor
        finally:
            executor.shutdown(wait=False, cancel_futures=True)
