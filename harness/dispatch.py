"""Dispatch over the executors: jobs handed to a ``concurrent.futures.Executor``, a bounded number in flight.

The engine under the runner's cells (:func:`gear_harness.runner.execute`) and the sweeps' points
(:func:`gear_harness.studies.sweep.run_sweeps`). :func:`executor_for` picks the executor: the one given, else the
one of :func:`use_executor` (when the caller honours it), else :class:`SerialExecutor` for one job and a thread
pool for more (each thread waiting on its job's sandboxed child); :mod:`gear_harness.executors` adds Dask.
:func:`dispatch` is the loop: it asks the caller for the next ready job while a slot is free, waits for the first
to end, and hands each ended future back; :func:`end_dispatch` is how every dispatch ends, normally or not (the
calls still pending are cancelled, and an interrupted run's children killed). An executor that loses a job
without a result raises :class:`CellLost` for it.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ThreadPoolExecutor, wait
from typing import Any

from .sandbox import kill_live_children


class CellLost(Exception):
    """Raised by an executor for a cell it lost without a row (its worker died, the cluster went away): the
    cell's row is *interrupted*, and a resumed run runs it again."""


#: the executor :func:`executor_for` takes when it is given none and honours the context (:func:`use_executor`)
_EXECUTOR: contextvars.ContextVar[Executor | None] = contextvars.ContextVar("gear_harness_executor", default=None)


@contextlib.contextmanager
def use_executor(executor: Executor | None):
    """Within the block, :func:`gear_harness.runner.execute` (and so :func:`gear_harness.runner.run_matrix`, and a
    study's stages) dispatches on ``executor`` when it is given none; ``None`` keeps the default."""
    token = _EXECUTOR.set(executor)
    try:
        yield executor
    finally:
        _EXECUTOR.reset(token)


def current_executor() -> Executor | None:
    """The executor of the enclosing :func:`use_executor` block, ``None`` outside one."""
    return _EXECUTOR.get()


class SerialExecutor(Executor):
    """Runs each submitted call at once, in the calling thread (the default: best for timing)."""

    def submit(self, fn: Callable, /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001
            future.set_exception(exc)
            if isinstance(exc, KeyboardInterrupt):
                raise
        return future


def executor_for(jobs: int, executor: Executor | None = None) -> tuple[Executor, bool]:
    """``(executor, own)``: ``executor`` when given (``own`` False), else one made for ``jobs`` jobs at once,
    :class:`SerialExecutor` for one and a thread pool for more (``own`` True: :func:`end_dispatch` shuts it down)."""
    if executor is not None:
        return executor, False
    return (SerialExecutor() if jobs == 1 else ThreadPoolExecutor(max_workers=jobs)), True


#: a job of :func:`dispatch`: the callable, its arguments, and the caller's tag handed back with its future
Job = tuple[Callable[..., Any], tuple, Any]


def dispatch(next_job: Callable[[], Job | None], on_done: Callable[[Any, Future], None], jobs: int,
             executor: Executor, own: bool) -> None:
    """Run jobs on ``executor``, at most ``jobs`` in flight: while a slot is free, ``next_job()`` gives the next
    job that may start now (``None``: none yet); once none may start, wait for the first in flight to end and call
    ``on_done(tag, future)`` for each ended one; done when nothing is in flight and none may start. However it
    ends (an exception of a callback, an interrupt), :func:`end_dispatch` ends it."""
    pending: dict[Future, Any] = {}
    try:
        while True:
            while len(pending) < jobs:
                job = next_job()
                if job is None:
                    break
                fn, args, tag = job
                pending[executor.submit(fn, *args)] = tag
            if not pending:
                break
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                on_done(pending.pop(future), future)
    finally:
        end_dispatch(pending, executor, own)


def end_dispatch(pending: Iterable[Future], executor: Executor, own: bool) -> None:
    """How a run that hands calls to ``executor`` ends, normally or not: the calls still ``pending`` are
    cancelled and, when there were any (the run was interrupted), the child processes in flight are killed
    with them (:func:`gear_harness.sandbox.kill_live_children`); an executor the run made itself (``own``) is shut
    down."""
    pending = list(pending)
    for future in pending:
        future.cancel()
    if pending:
        kill_live_children()  # interrupted: the calls in flight are lost, their processes go too
    if own:
        executor.shutdown(wait=False, cancel_futures=True)
