"""The fork sandbox: one job (a cell, a timing round, a reference, a sweep point) in a child process of its own.

:func:`run_in_child` forks a child that enters the sandbox (:func:`enter_child`: it dies with its parent, leads
its own process group, takes the memory limit, and lets an interrupt end it), runs the job and sends one message
back. The parent waits at most a hard limit, then kills the child's whole process group (what a plugin started
goes with it), and says how the child ended: ``("result", message)``, ``("timeout", None)`` or ``("died", exit
code)``. :func:`death` words a death as a cell's status and message; :func:`interrupted` tells a kill from
outside (:data:`EXTERNAL_SIGNALS`: run again on resume) from a crash.

A child is also the *subreaper* of what it starts (``PR_SET_CHILD_SUBREAPER``): a process a plugin starts in a
session of its own (``start_new_session=True``) leaves the child's process group, but stays its descendant. The
child kills every descendant before it sends its message (:func:`kill_descendants`), and the parent kills the
descendants of a child it kills (a hang), so that no process a job started outlives it, and a ``run … | cat``
does not wait for one holding the pipe. A child that dies first (a segfault, say) cannot; what it started is then
found by the mark every process it starts inherits with its environment (:data:`MARK_ENV`, :func:`kill_marked`)
and killed by the parent (not a process that cleared its environment).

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
    _become_subreaper()
    _mark_environment()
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


def _become_subreaper() -> None:
    """Make this process the subreaper of its descendants (Linux): an orphan among them, one a plugin started in
    a session of its own whose parent has gone, is reparented here, so that :func:`kill_descendants` finds it."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER
    except (OSError, AttributeError):
        pass


def descendants(pid: int) -> list[int]:
    """The pids of every live descendant of process ``pid`` (children, theirs, …), read from ``/proc``; [] where
    there is no ``/proc``. A process that is gone, ended (a zombie) or unreadable is left out."""
    parents: dict[int, list[int]] = {}
    try:
        entries = os.scandir("/proc")
    except OSError:
        return []
    with entries:
        for entry in entries:
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/stat", "rb") as stat:
                    # "pid (comm) state ppid ...": comm may hold blanks and parentheses
                    state, ppid = stat.read().rsplit(b")", 1)[1].split()[:2]
            except (OSError, ValueError, IndexError):
                continue
            if state != b"Z":  # an ended process (a zombie) has no children left and cannot be killed
                parents.setdefault(int(ppid), []).append(int(entry.name))
    found: dict[int, None] = {}
    todo = [pid]
    while todo:
        for child in parents.get(todo.pop(), ()):
            if child not in found:
                found[child] = None
                todo.append(child)
    return list(found)


def kill_descendants(pid: int | None = None) -> int:
    """SIGKILL every descendant of process ``pid`` (default: this one), those in other sessions included; returns
    how many were signalled. Called by a sandboxed child before it sends its message, and by the parent for a
    child it kills."""
    pid = os.getpid() if pid is None else pid
    if pid == os.getpid() and not _has_children():
        return 0  # nothing to look for (a subreaper's orphaned descendants are its children): no /proc scan
    count = 0
    for _ in range(3):  # a descendant may fork while it is being killed: look again
        found = descendants(pid)
        if not found:
            break
        for other in found:
            try:
                os.kill(other, signal.SIGKILL)
                count += 1
            except OSError:
                pass
        if pid == os.getpid():
            _reap()
    return count


def _has_children() -> bool:
    """Whether this process has a child, alive or ended (an ended one is collected on the way)."""
    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return False
    except OSError:
        return True
    return True


def _reap() -> None:
    """Collect the ended children of this process (a subreaper is handed orphans, which it must wait for)."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        except OSError:
            return
        if pid == 0:
            return


#: the environment variable a sandboxed child marks itself with (``"<parent pid>:<child pid>"`` tokens, one per
#: level of sandboxing): the processes it starts inherit it, so that the parent can find those a crashed child
#: left (:func:`kill_marked`)
MARK_ENV = "GEAR_HARNESS_SANDBOX"


def _token(parent: int, child: int) -> str:
    return f"{parent}:{child}"


def _mark_environment() -> None:
    """Add this child's token to :data:`MARK_ENV` (inherited by every process it starts with the environment)."""
    token = _token(os.getppid(), os.getpid())
    os.environ[MARK_ENV] = " ".join(filter(None, (os.environ.get(MARK_ENV, ""), token)))


def kill_marked(child: int) -> int:
    """SIGKILL every process whose environment holds the token of the sandboxed child ``child`` of this process (what
    it started and left behind when it died: in a session of its own, reparented to init); returns how many. Reads
    ``/proc/<pid>/environ``, so it finds only this user's processes, and not those that cleared their environment."""
    token = _token(os.getpid(), child).encode()
    count = 0
    try:
        entries = [entry.name for entry in os.scandir("/proc") if entry.name.isdigit()]
    except OSError:
        return 0
    for name in entries:
        try:
            with open(f"/proc/{name}/environ", "rb") as environ:
                variables = environ.read().split(b"\0")
        except OSError:
            continue
        prefix = MARK_ENV.encode() + b"="
        if any(v.startswith(prefix) and token in v[len(prefix):].split() for v in variables):
            try:
                os.kill(int(name), signal.SIGKILL)
                count += 1
            except OSError:
                pass
    return count


def kill_group(process, tree: bool = False) -> None:
    """Kill ``process`` and every process of its group (what a plugin started); with ``tree``, while it is still
    alive, its descendants in other sessions too (:func:`kill_descendants`: a job killed before it could)."""
    if process.pid is None:
        return
    if tree and process.is_alive():
        kill_descendants(process.pid)
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError, OSError):
        pass
    if process.is_alive():
        process.kill()


class _Reaping:
    """The child's end of the pipe, handed to the job: its descendants are killed (:func:`kill_descendants`)
    before its message is sent, so that none outlives the job, and a pipe a plugin closed (its file descriptors
    closed, say) ends the child quietly, without a traceback: the parent reports a death without a result."""

    def __init__(self, conn) -> None:
        self._conn = conn

    def send(self, message: Any) -> None:
        kill_descendants()
        try:
            self._conn.send(message)
        except OSError:
            _quiet_exit(EXIT_PIPE_LOST)

    def close(self) -> None:
        try:
            self._conn.close()
        except OSError:
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._conn, name)


#: the exit code of a child whose pipe to the parent was closed under it (by a plugin) before it could answer
EXIT_PIPE_LOST = 121


def _quiet_exit(code: int) -> None:
    """End this child now, with ``code``, after killing its descendants: nothing more is printed."""
    kill_descendants()
    os._exit(code)


def _sandboxed(conn, target: Callable, limit: int, *args: Any) -> None:
    """The child's body: :func:`enter_child`, then ``target(conn, *args)``; its descendants are killed when it
    ends (a job that sent its message has killed them already)."""
    enter_child(limit)
    try:
        target(_Reaping(conn), *args)
    except BaseException:
        kill_descendants()
        raise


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
    timed_out = died = False
    try:
        if parent.poll(hard_limit):
            try:
                return "result", parent.recv()
            except EOFError:
                pass
        else:
            timed_out = True
            return "timeout", None
        process.join(KILL_GRACE)
        died = True
        return "died", process.exitcode
    finally:
        parent.close()
        kill_group(process, tree=timed_out)
        process.join(KILL_GRACE)
        if died:  # a child that crashed could not end what it started: find it by its mark
            kill_marked(process.pid)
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
    if exitcode == EXIT_PIPE_LOST:
        return Status.FAILED, ("the cell's process lost its pipe to the harness (a file descriptor closed under it) "
                               "and could not give its result")
    return Status.FAILED, f"the cell's process died (exit code {exitcode}) without giving a result"


def kill_live_children() -> None:
    """Kill every child in flight, and refuse new ones (:func:`run_in_child`) until :func:`begin_run`: the threads
    of an interrupted run that were about to fork start nothing."""
    with _LIVE_LOCK:
        _STOPPING.set()
        for process in list(_LIVE):
            kill_group(process, tree=True)


def begin_run() -> None:
    """A run begins: children may be started again (after an interrupted run in this process)."""
    _STOPPING.clear()
