"""The fork sandbox: one job (a cell, a timing round, a reference, a sweep point) in a child process of its own.

:func:`run_in_child` forks a child that enters the sandbox (:func:`enter_child`: it dies with its parent, leads
its own process group, takes the memory limit, and lets an interrupt end it), runs the job and sends one message
back. The parent waits at most a hard limit, then kills the child's whole process group (what a plugin started
goes with it), and says how the child ended: ``("result", message)``, ``("timeout", None)`` or ``("died", exit
code)``. :func:`death` words a death as a cell's status and message; :func:`interrupted` tells a kill from
outside (:data:`EXTERNAL_SIGNALS`: run again on resume) from a crash.

The children in flight are recorded, so that an interrupted run kills them all (:func:`kill_live_children`) and
starts no more until the next run begins (:func:`begin_run`). The parent's objects are frozen across the fork
(:data:`FREEZE_BEFORE_FORK`).
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable
from typing import Any

from .core import Status

#: seconds a killed child is given to go before it is killed for good
KILL_GRACE = 5.0
#: the longest wait the platform can do: ``Connection.poll`` and ``select`` take milliseconds in a C int
MAX_WAIT = min(threading.TIMEOUT_MAX, (2**31 - 1) / 1000.0)
#: signals that end a process from outside (a user's kill, the OOM killer, an interrupt, a hang-up): a
#: job ended by one of them is *interrupted* and runs again on resume; any other signal is a crash
EXTERNAL_SIGNALS = frozenset({signal.SIGKILL, signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT})
#: the environment variable that turns :data:`FREEZE_BEFORE_FORK` off ("0") or on (anything else), read at import
#: (so that it reaches processes that import the sandbox themselves, such as Dask workers)
FREEZE_ENV = "GEAR_HARNESS_GC_FREEZE"
#: whether :func:`run_in_child` calls ``gc.freeze()`` right before it forks a child and ``gc.unfreeze()`` in the
#: parent right after: the child starts with the parent's objects in the collector's permanent generation, so its
#: collections (one before each timing run) neither walk them nor write their GC headers, which would copy the
#: parent's memory pages into the child (copy-on-write); the parent collects as before. It changes no result,
#: only the cost of starting and timing a cell (results/benchmarks/executors.md).
FREEZE_BEFORE_FORK = os.environ.get(FREEZE_ENV, "1").strip() != "0"

#: the memory limit of this process (bytes), set in a sandboxed child (:func:`enter_child`); 0 when none
_MEMORY_LIMIT = 0
#: the child processes in flight, killed when a run is interrupted
_LIVE: set = set()
_LIVE_LOCK = threading.Lock()
#: set while a run is being interrupted: no more children are started (:func:`kill_live_children`)
_STOPPING = threading.Event()


def signal_name(number: int) -> str:
    """``"SIGKILL"`` for 9, ``"signal 99"`` for a number that names no signal."""
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


def interrupted(exitcode: int | None) -> bool:
    """Whether a child that ended with ``exitcode`` was killed from outside (:data:`EXTERNAL_SIGNALS`)."""
    return exitcode is not None and exitcode < 0 and -exitcode in EXTERNAL_SIGNALS


def memory_text(limit: int) -> str:
    """A memory limit in bytes as the messages say it: ``"2 GiB"``."""
    return f"{limit / 2**30:.3g} GiB"


def memory_limit() -> int:
    """The memory limit (bytes of address space added) this process runs under, 0 when none."""
    return _MEMORY_LIMIT


def enter_child(limit: int = 0) -> None:
    """What a sandboxed child does first: die with the parent, lead its own process group (so that processes a
    plugin starts are ended with the job), take the memory limit (``limit`` bytes of address space on top of what
    it has now; 0: none), and let an interrupt end it. The parent's objects stay frozen
    (:data:`FREEZE_BEFORE_FORK`); the lock the forking thread held, and the parent's record of its children, are
    made anew, for a job that runs jobs itself."""
    global _MEMORY_LIMIT, _LIVE, _LIVE_LOCK, _STOPPING
    _LIVE, _LIVE_LOCK, _STOPPING = set(), threading.Lock(), threading.Event()
    _die_with_parent()
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    if limit:
        import resource

        try:
            soft, hard = resource.getrlimit(resource.RLIMIT_AS)
            # on top of the address space the child starts with (the parent's, mostly shared and not resident)
            wanted = limit + _address_space()
            ceiling = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
            resource.setrlimit(resource.RLIMIT_AS, (ceiling, hard))
            _MEMORY_LIMIT = limit if ceiling == wanted else ceiling
        except (ValueError, OSError):
            pass


def _address_space() -> int:
    """Bytes of address space this process has now (``VmSize``), 0 when the platform does not say."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as status:
            for line in status:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _die_with_parent() -> None:
    """Ask Linux to kill this process when its parent dies (a killed run leaves no orphans)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def kill_group(process) -> None:
    """Kill ``process`` and every process of its group (what a plugin started)."""
    if process.pid is None:
        return
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, OSError):
        pass
    if process.is_alive():
        process.kill()


def _sandboxed(conn, target: Callable, limit: int, *args: Any) -> None:
    """The child's body: :func:`enter_child`, then ``target(conn, *args)``."""
    enter_child(limit)
    target(conn, *args)


def run_in_child(target: Callable, args: tuple, hard_limit: float, memory_limit: int = 0) -> tuple[str, Any]:
    """Run ``target(conn, *args)`` in a forked child (entered with :func:`enter_child` and ``memory_limit`` bytes)
    that sends one message on ``conn``. Returns ``("result", message)``, ``("timeout", None)`` when nothing came
    within ``hard_limit`` seconds (the child is killed), or ``("died", exit code)``. The child's process group is
    killed when it ends. While a run is being interrupted (:func:`kill_live_children`, until the next
    :func:`begin_run`) no child is started: the call returns ``("died", -SIGINT)``, which the callers take for an
    interruption."""
    ctx = multiprocessing.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_sandboxed, args=(child, target, memory_limit or 0, *args), daemon=True)
    # started and recorded in one step, so that kill_live_children never misses a child forked as it runs;
    # one fork at a time also keeps a thread's gc.unfreeze() from thawing another's fork
    with _LIVE_LOCK:
        if _STOPPING.is_set():  # the run is being interrupted: start nothing more
            parent.close()
            child.close()
            return "died", -signal.SIGINT
        if FREEZE_BEFORE_FORK:
            gc.freeze()
            try:
                process.start()
            finally:
                gc.unfreeze()  # in the parent only: the child keeps the frozen generation
        else:
            process.start()
        _LIVE.add(process)
    try:
        os.setpgid(process.pid, process.pid)  # also done in the child: whichever runs first
    except OSError:
        pass
    child.close()
    try:
        if parent.poll(hard_limit):
            try:
                return "result", parent.recv()
            except EOFError:
                pass
        else:
            return "timeout", None
        process.join(KILL_GRACE)
        return "died", process.exitcode
    finally:
        parent.close()
        kill_group(process)
        process.join(KILL_GRACE)
        with _LIVE_LOCK:
            _LIVE.discard(process)


def death(exitcode: int | None, memory_limit: int = 0) -> tuple[Status, str]:
    """Why a cell's process ended without giving its result: killed from outside (*interrupted*, run again on
    resume), crashed on a signal (``memory_limit``: the limit it ran under, named as a possible cause), or
    exited."""
    if exitcode is not None and exitcode < 0:
        name = signal_name(-exitcode)
        if interrupted(exitcode):
            return Status.INTERRUPTED, (f"interrupted: the cell's process was killed by {name} from outside the "
                                        "harness (a kill, the OOM killer, an interrupt); a resumed run runs it again")
        note = ""
        if memory_limit and -exitcode in (signal.SIGABRT, signal.SIGSEGV, signal.SIGBUS):
            note = f" (with a memory limit of {memory_text(memory_limit)}, a failed allocation can do this)"
        return Status.FAILED, f"the cell's process crashed with {name}{note}"
    return Status.FAILED, f"the cell's process died (exit code {exitcode}) without giving a result"


def kill_live_children() -> None:
    """Kill every child in flight, and refuse new ones (:func:`run_in_child`) until :func:`begin_run`: the threads
    of an interrupted run that were about to fork start nothing."""
    with _LIVE_LOCK:
        _STOPPING.set()
        for process in list(_LIVE):
            kill_group(process)


def begin_run() -> None:
    """A run begins: children may be started again (after an interrupted run in this process)."""
    _STOPPING.clear()
