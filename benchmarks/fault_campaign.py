"""The fault campaigns of issues 8 and 20: every fault costs at most its own row, every bad input a clear error, no
file damaged. Writes results/benchmarks/faults.md (atomically) and prints the same tables.

Usage::

    python benchmarks/fault_campaign.py              # every trial (several minutes on 2 cores)
    python benchmarks/fault_campaign.py --quick      # a subset (a minute or two)
    python benchmarks/fault_campaign.py --only faults,inputs --jobs 4 --out /tmp/faults.md
    python benchmarks/fault_campaign.py --root /tmp/other-checkout   # test another source tree
    python benchmarks/fault_campaign.py --only issue20 --json after.json --before before.json  # issue 20 only

Every trial runs the real command line, ``python -m gear_harness``, in a subprocess of its own session, in a
temporary folder of its own (its working directory, its ``--db``, its reference cache), with the faulty
plugins of ``tests/faulty_plugins`` installed by entry point (``gear_harness_faulty.install``). Nothing in
the repository is written to, except the report. Four categories:

1. **faults**: one run per faulty method (beside the healthy ``scipy-rk45`` and ``rk4`` on ``dahlquist``),
   per problem factory that raises and per reference that fails. *Survived*: the run exits 0 without a
   traceback, every cell has its row, the healthy cells are ok, and no process of the run outlives it
   (the ``sleep 600`` grandchildren of ``faulty-fork`` included). *Rows lost*: cells without a row.
   *Contract met*: the faulty row is the one ``gear_harness_faulty.CONTRACT`` asks for.
2. **interrupts**, on a matrix of a few cells (``faulty-slow``, an honest solver that pauses, at several
   tolerances, and ``rk4``): kill -9 of the whole run at random moments, SIGINT of the run's process group
   (Ctrl-C) and of its main process alone, kill -9 of one child, SIGINT to the children only. Then the
   same run again, to completion. *Rows lost*: cells that started but have no row, beyond the cells that
   can be in flight (``--jobs``); *duplicates*: rows beyond one per cell; *wrong rows*: after the resumed
   run, rows that are not ok or differ (status, err_final, nfev) from an uninterrupted run.
3. **stores**: a store damaged in one way (truncated at several lengths, garbage, zeroed pages, a foreign
   SQLite file with and without a ``results`` table, a schema version that is not an integer or from the
   future, a read-only file, a read-only folder, a folder as ``--db``, a file as the store's folder, a full
   disk), then ``run`` and ``report`` on it. *Clean*: exit 1 or 2 with one line ``gear-harness: error: …``
   on stderr and no traceback; *modified*: the sha256 of a file in the store's folder changed, or a file
   appeared or went. A full disk is a tmpfs in a private mount namespace (``unshare -m``, needs root) and,
   everywhere, a file-size limit (``RLIMIT_FSIZE``, writes fail with EFBIG); for these "damaged" also
   means the store no longer passes ``PRAGMA integrity_check`` or lost a row. As root, read-only files are
   simulated in a user namespace (``unshare --user``) where root's permission override does not apply.
4. **inputs**: about 150 bad command lines, each expected to exit 2 with a message; each runs with a 60 s
   time-out (a *hang*) and, for the machine's sake, a soft address-space limit of 12 GiB (``prlimit``).
5. **issue 20**, one family per item of the issue (:data:`FAMILIES`, each an ``--only`` name; ``issue20``: all),
   a few trials each, with only the plugins of ``gear_harness_faulty.third_round`` it tests installed. Each trial
   is classified (:data:`VERDICTS3`) as clean / traceback / hang / damage / data lost / silent wrong (or other);
   a command still running after ``--timeout`` s (60) is a hang. ``--json`` writes every trial's verdict;
   ``--before`` reads such a file of the old code for a before → after table per family.

``--root`` selects the code under test: a checkout (its ``harness/``, ``methods/`` and ``problems/`` are mapped to
``gear_harness`` by links under the scratch folder, as the editable install maps them) or a folder that holds
``gear_harness/`` itself; the Python running the campaign (and every trial) is this one, ``sys.executable``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import hashlib
import json
import math
import os
import platform
import random
import re
import shlex
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "faulty_plugins"
REPORT = ROOT / "results" / "benchmarks" / "faults.md"
PY = sys.executable
HEALTHY = ("scipy-rk45", "rk4")
#: seconds a bad command line may take before it counts as a hang
INPUT_TIMEOUT = 60.0
#: the soft address-space limit of the bad-input trials (a bad input must not take the machine down)
INPUT_MEMORY = 12 * 2**30
#: the address-space limit (soft and hard) of the faulty-memory trial's run, which its cell inherits
MEMORY_TRIAL_LIMIT = 3 * 2**30
#: how long the processes of a run may outlive it before they count as strays
STRAY_GRACE = 5.0
#: base options of every run: small and quick
BASE = ("--repeats", "1", "--time-budget", "0.2")

faulty: Any = None  # gear_harness_faulty, imported in main() once the source tree is on sys.path


# ---------------------------------------------------------------------------------------------
# Processes
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class Outcome:
    """What one command line did."""

    argv: list[str]
    code: int | None  #: None when it hung (then it was killed)
    out: str
    err: str
    seconds: float
    strays: list[str] = dataclasses.field(default_factory=list)  #: processes that outlived it

    @property
    def hung(self) -> bool:
        return self.code is None

    @property
    def traceback(self) -> bool:
        return "Traceback (most recent call last)" in self.err

    @property
    def clean_error(self) -> bool:
        lines = [line for line in self.err.splitlines() if line.strip()]
        return (self.code in (1, 2) and not self.traceback and len(lines) == 1
                and lines[0].startswith("gear-harness: error:"))

    def last_output(self) -> str:
        lines = self.out.strip().splitlines()
        return lines[-1] if lines else ""

    def first_error_line(self, limit: int = 110) -> str:
        lines = [line.strip() for line in self.err.splitlines() if line.strip()]
        if not lines:
            return ""
        text = lines[-1] if self.traceback else lines[0]
        return text if len(text) <= limit else text[: limit - 1] + "…"


def _proc_table() -> dict[int, tuple[str, int, int, str]]:
    """pid -> (state, ppid, session, command) of every process."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                text = handle.read()
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                command = handle.read().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        fields = text.rsplit(")", 1)[1].split()
        table[int(entry)] = (fields[0], int(fields[1]), int(fields[3]), command)
    return table


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as handle:
            return handle.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return False


def descendants(pid: int) -> list[int]:
    table = _proc_table()
    children: dict[int, list[int]] = {}
    for child, (state, ppid, _, _) in table.items():
        if state not in ("Z", "X"):
            children.setdefault(ppid, []).append(child)
    out, todo = [], list(children.get(pid, []))
    while todo:
        child = todo.pop()
        out.append(child)
        todo += children.get(child, [])
    return out


def session_members(sid: int) -> dict[int, str]:
    return {pid: cmd for pid, (state, _, session, cmd) in _proc_table().items()
            if session == sid and state not in ("Z", "X") and pid != os.getpid()}


def kill_pids(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


class Trial:
    """A temporary folder with everything one trial needs: its working directory, store, cache, pid file."""

    def __init__(self, parent: Path, name: str, base_env: dict[str, str]):
        self.dir = Path(tempfile.mkdtemp(prefix=_safe(name) + "-", dir=parent))
        self.db = self.dir / "results.sqlite"
        self.pidfile = self.dir / "grandchildren.pids"
        self.log = self.dir / "slow.log"
        (self.dir / "cwd").mkdir()
        self.env = dict(base_env)
        self.env.update(GEAR_HARNESS_CACHE=str(self.dir / "cache"), FAULTY_PIDFILE=str(self.pidfile),
                        FAULTY_SLOW_LOG=str(self.log), MPLCONFIGDIR=str(self.dir / "mpl"))

    def start(self, args: Sequence[str], wrap: Sequence[str] = (), cwd: Path | None = None,
              **env: str) -> subprocess.Popen:
        return subprocess.Popen([*wrap, PY, "-m", "gear_harness", *args], cwd=cwd or self.dir / "cwd",
                                env={**self.env, **env}, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, errors="replace", start_new_session=True)

    def finish(self, proc: subprocess.Popen, started: float, timeout: float) -> Outcome:
        try:
            out, err = proc.communicate(timeout=max(0.1, timeout - (time.perf_counter() - started)))
            code = proc.returncode
        except subprocess.TimeoutExpired:
            _killpg(proc.pid)
            out, err = proc.communicate()
            code = None
        seconds = time.perf_counter() - started
        outcome = Outcome(list(proc.args), code, out, err, seconds)
        deadline = time.monotonic() + STRAY_GRACE
        while True:
            members = session_members(proc.pid)
            grandchildren = {pid: "sleep 600 (faulty-fork)" for pid in self.grandchildren() if alive(pid)}
            left = {**members, **grandchildren}
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        outcome.strays = [f"{pid} {cmd[:60]}" for pid, cmd in left.items()]
        kill_pids(left)
        _killpg(proc.pid)
        return outcome

    def run(self, args: Sequence[str], timeout: float = 120.0, wrap: Sequence[str] = (), cwd: Path | None = None,
            **env: str) -> Outcome:
        started = time.perf_counter()
        return self.finish(self.start(args, wrap, cwd, **env), started, timeout)

    def grandchildren(self) -> list[int]:
        try:
            return [int(x) for x in self.pidfile.read_text().split()]
        except (OSError, ValueError):
            return []

    def slow_log(self) -> list[tuple[int, float]]:
        try:
            lines = self.log.read_text().splitlines()
        except OSError:
            return []
        out = []
        for line in lines:
            parts = line.split()
            if len(parts) == 2:
                try:
                    out.append((int(parts[0]), float(parts[1])))
                except ValueError:
                    pass
        return out


def _killpg(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)[:40] or "trial"


def run_args(db: Path | str, problems: Sequence[str], methods: Sequence[str], rtol: str = "1e-4", h: str = "0.01",
             time_limit: float = 2.0, extra: Sequence[str] = ()) -> list[str]:
    args = ["run", "--rtol", rtol, "--h", h, *BASE, "--time-limit", f"{time_limit:g}", "--db", str(db), *extra]
    for problem in problems:
        args += ["-p", problem]
    for method in methods:
        args += ["-m", method]
    return args


def read_rows(db: Path) -> list[dict[str, Any]] | None:
    """The rows of a store (each its JSON with the indexed columns), or None when it cannot be read."""
    if not db.is_file():
        return None
    try:
        conn = sqlite3.connect(db, timeout=5.0)
        try:
            found = conn.execute("SELECT key, status, run_id, row FROM results").fetchall()
        finally:
            conn.close()
    except sqlite3.Error:
        return None
    rows = []
    for key, status, run_id, text in found:
        try:
            data = json.loads(text)
        except (TypeError, ValueError):
            data = {}
        data.update(key=key, status=status, run_id=run_id)
        rows.append(data)
    return rows


def integrity(db: Path) -> str:
    try:
        conn = sqlite3.connect(db, timeout=5.0)
        try:
            return str(conn.execute("PRAGMA integrity_check").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.Error as exc:
        return f"{type(exc).__name__}: {exc}"


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or value in ("nan", "")


def _short(text: Any, limit: int = 70) -> str:
    s = " ".join(str(text if text is not None else "").split())
    s = s.encode("utf-8", "backslashreplace").decode("utf-8")
    return s if len(s) <= limit else s[: limit - 1] + "…"


# ---------------------------------------------------------------------------------------------
# 1. Faults
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class FaultResult:
    fault: str
    kind: str
    outcome: Outcome
    expected: int
    stored: int
    healthy_ok: bool
    contract: bool
    faulty_rows: str
    notes: list[str]

    @property
    def survived(self) -> bool:
        return (self.outcome.code == 0 and not self.outcome.traceback and self.stored == self.expected
                and self.healthy_ok and not self.outcome.strays)

    @property
    def lost(self) -> int:
        return max(0, self.expected - self.stored)


def fault_trials(quick: bool) -> list[tuple[str, str]]:
    methods = list(faulty.CONTRACT)
    problems = list(faulty.FACTORY_FAULTS) + list(faulty.REFERENCE_FAULTS)
    if quick:
        methods = ["faulty-raise", "faulty-segfault", "faulty-exit", "faulty-selfkill9", "faulty-sleep",
                   "faulty-fork", "faulty-negative-counters", "faulty-writes-y0", "faulty-surrogate-message"]
        problems = ["faulty-factory-zerodiv", "faulty-ref-segfault", "faulty-ref-raise"]
    return [(m, "method") for m in methods] + [(p, "problem") for p in problems]


def run_fault(parent: Path, base_env: dict[str, str], fault: str, kind: str) -> FaultResult:
    trial = Trial(parent, fault, base_env)
    notes: list[str] = []
    if kind == "method":
        problems, methods = ["dahlquist"], [fault, *HEALTHY]
        limit = 10.0 if fault == "faulty-memory" else 2.0
    else:
        problems, methods, limit = [fault, "dahlquist"], list(HEALTHY), 2.0
    expected = len(problems) * len(methods)
    wrap: list[str] = []
    if fault == "faulty-memory":  # the command line has no memory option: the cell inherits this hard limit
        if shutil.which("prlimit"):
            wrap = ["prlimit", f"--as={MEMORY_TRIAL_LIMIT}:{MEMORY_TRIAL_LIMIT}", "--"]
        else:
            notes.append("no prlimit: FAULTY_MEMORY_CAP stops faulty-memory")
    outcome = trial.run(run_args(trial.db, problems, methods, time_limit=limit), timeout=180.0, wrap=wrap)
    rows = read_rows(trial.db) or []
    keys = {r["key"] for r in rows}
    stored = len(keys)
    healthy = [r for r in rows if r.get("method") in HEALTHY and r.get("problem") == "dahlquist"]
    healthy_ok = len(healthy) == len(HEALTHY) and all(r["status"] == "ok" for r in healthy)
    if outcome.strays:
        notes.append("strays: " + "; ".join(outcome.strays))
    if outcome.code != 0:
        notes.append(f"exit {outcome.code}: {outcome.first_error_line()}")
    if kind == "method":
        mine = [r for r in rows if r.get("method") == fault]
        status, _ = faulty.CONTRACT[fault]
        contract = len(mine) == 1 and mine[0]["status"] == status and faulty.message_ok(fault, mine[0].get("message"))
        if fault in ("faulty-fork", "faulty-fork-hang"):
            contract = contract and not any("faulty-fork" in stray for stray in outcome.strays)
        faulty_rows = "; ".join(f"{r['status']}: {_short(r.get('message'), 60)}" for r in mine) or "no row"
    else:
        mine = [r for r in rows if r.get("problem") == fault]
        if fault in faulty.FACTORY_FAULTS:
            exception = "ZeroDivisionError" if "zerodiv" in fault else "RuntimeError"
            contract = len(mine) == len(HEALTHY) and all(
                r["status"] == "failed" and fault in str(r.get("message")) and exception in str(r.get("message"))
                and r.get("problem_hash") for r in mine)
            faulty_rows = "; ".join(sorted({f"{r['status']}: {_short(r.get('message'), 60)}" for r in mine}))
        else:
            computed = fault in faulty.COMPUTED_REFERENCE_FAULTS

            def good(r: dict[str, Any]) -> bool:
                if r["status"] != "ok" or _missing(r.get("wall_median")) or not _missing(r.get("err_final")):
                    return False
                if computed:
                    return r.get("reference_status") in ("failed", "timeout") and bool(r.get("reference_message"))
                return bool(r.get("metrics_message"))

            contract = len(mine) == len(HEALTHY) and all(good(r) for r in mine)
            if fault == "faulty-ref-slow" and outcome.seconds >= 60:
                contract = False
                notes.append(f"took {outcome.seconds:.0f} s")
            faulty_rows = "; ".join(
                f"{r['method']} {r['status']}, ref {r.get('reference_status') or '-'}: "
                + _short(r.get("reference_message") or r.get("metrics_message")
                         or f"err_final={r.get('err_final')}", 50)
                for r in mine)
    return FaultResult(fault, kind, outcome, expected, stored, healthy_ok, bool(contract), faulty_rows or "no row",
                       notes)


# ---------------------------------------------------------------------------------------------
# 2. Interrupts
# ---------------------------------------------------------------------------------------------

INTERRUPT_RTOLS = ("1e-3", "1e-4", "1e-5", "1e-6", "1e-7", "1e-8")
SLOW_SECONDS = "0.4"


def interrupt_args(db: Path, jobs: int) -> list[str]:
    return run_args(db, ["dahlquist"], ["faulty-slow", "rk4"], rtol=",".join(INTERRUPT_RTOLS), h="0.01,0.005",
                    time_limit=20.0, extra=["--jobs", str(jobs)])


INTERRUPT_CELLS = len(INTERRUPT_RTOLS) + 2


@dataclasses.dataclass
class InterruptResult:
    trial: str
    jobs: int
    after: str
    outcome: Outcome | None
    stored: int
    in_flight: int
    lost: int
    duplicates: int
    wrong: int
    rerun_finished: int
    resumed: bool
    notes: list[str]


def _signature(row: dict[str, Any]) -> tuple:
    err = row.get("err_final")
    try:
        err = round(float(err), 12) if err is not None else None
    except (TypeError, ValueError):
        pass
    return row.get("status"), err, row.get("nfev")


def calibrate(parent: Path, base_env: dict[str, str]) -> tuple[dict[str, tuple], float, str]:
    trial = Trial(parent, "calibration", base_env)
    outcome = trial.run(interrupt_args(trial.db, 1), timeout=300.0, FAULTY_SLOW_SECONDS=SLOW_SECONDS)
    rows = read_rows(trial.db) or []
    good = outcome.code == 0 and len(rows) == INTERRUPT_CELLS and all(r["status"] == "ok" for r in rows)
    note = "" if good else (f"the uninterrupted run failed: exit {outcome.code}, {len(rows)} rows, "
                            f"{outcome.first_error_line()}")
    return {_cell_id(r): _signature(r) for r in rows}, outcome.seconds, note


def _cell_id(row: dict[str, Any]) -> tuple:
    return row.get("problem"), row.get("params"), row.get("method"), row.get("setting")


def run_interrupt(parent: Path, base_env: dict[str, str], name: str, jobs: int, rng: random.Random,
                  calibration: dict[str, tuple]) -> InterruptResult:
    trial = Trial(parent, name, base_env)
    args = interrupt_args(trial.db, jobs)
    notes: list[str] = []
    started = time.perf_counter()
    proc = trial.start(args, FAULTY_SLOW_SECONDS=SLOW_SECONDS)
    target = rng.randint(1, len(INTERRUPT_RTOLS) - 1)  # signal once this many faulty-slow solves have started
    delay = rng.uniform(0.0, 0.5)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len({r for _, r in trial.slow_log()}) < target and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(delay)
    after = f"{time.perf_counter() - started:.1f} s (cell {target} + {delay:.2f} s)"
    targets: list[int] = []
    family = descendants(proc.pid)  # the processes of the run: none may outlive it
    if proc.poll() is not None:
        notes.append("the run ended before the signal")
    elif name.startswith("kill9-run"):
        _killpg(proc.pid)
    elif name == "sigint-run":
        os.killpg(proc.pid, signal.SIGINT)
    elif name == "sigint-main":
        proc.send_signal(signal.SIGINT)
    elif name == "kill9-child":
        log = trial.slow_log()
        pid = log[-1][0] if log else None
        if pid and pid != proc.pid and alive(pid):
            os.kill(pid, signal.SIGKILL)
            targets.append(pid)
        else:
            notes.append("no child to kill")
    elif name == "sigint-children":
        targets = descendants(proc.pid)
        for pid in targets:
            try:
                os.kill(pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    signalled = time.perf_counter()
    outcome = trial.finish(proc, started, timeout=(signalled - started) + 90.0)
    if name.startswith("sigint-") and name != "sigint-children":
        if outcome.code is not None and outcome.seconds - (signalled - started) > 15:
            notes.append(f"took {outcome.seconds - (signalled - started):.0f} s to stop after SIGINT")
        if outcome.code != 130:
            notes.append(f"exit {outcome.code} (130 expected)")
    if name in ("kill9-child", "sigint-children") and outcome.code != 0:
        notes.append(f"exit {outcome.code}: {outcome.first_error_line()}")
    if outcome.traceback:
        notes.append("traceback: " + outcome.first_error_line())
    left = [pid for pid in family if alive(pid)]
    kill_pids(left)
    strays = outcome.strays + [f"{pid} (a process of the run)" for pid in left]
    if strays:
        notes.append("strays: " + "; ".join(strays))
    state = integrity(trial.db) if trial.db.exists() else "ok (no store yet)"
    if state != "ok" and not state.startswith("ok"):
        notes.append(f"store damaged: {state}")
    before = read_rows(trial.db) or []
    started_cells = {rtol for _, rtol in trial.slow_log()}
    stored_slow = {float(r["rtol"]) for r in before if r.get("method") == "faulty-slow" and r.get("rtol") is not None}
    in_flight = len(started_cells - stored_slow)
    lost = max(0, in_flight - jobs)
    # a resumed run, to completion
    again = trial.run(args, timeout=300.0, FAULTY_SLOW_SECONDS=SLOW_SECONDS)
    after_rows = read_rows(trial.db) or []
    resumed = again.code == 0 and not again.traceback
    if not resumed:
        notes.append(f"resume: exit {again.code}: {again.first_error_line()}")
    ids = [_cell_id(r) for r in after_rows]
    duplicates = len(ids) - len(set(ids))
    wrong = sum(1 for r in after_rows if calibration.get(_cell_id(r)) != _signature(r) or r["status"] != "ok")
    wrong += max(0, INTERRUPT_CELLS - len(set(ids)))  # cells still without a row after the resume
    first_ids = {r["key"]: r["run_id"] for r in before if r["status"] == "ok"}
    rerun = sum(1 for r in after_rows if r["key"] in first_ids and r["run_id"] != first_ids[r["key"]])
    bad_before = [r for r in before if r["status"] not in ("ok", "interrupted")]
    if bad_before:
        notes.append("rows before the resume: " + "; ".join(
            f"{r['method']} {r.get('setting')}: {r['status']}: {_short(r.get('message'), 50)}" for r in bad_before))
    return InterruptResult(name, jobs, after, outcome, len(before), in_flight, lost, duplicates, wrong, rerun,
                           resumed, notes)


def interrupt_trials(quick: bool) -> list[tuple[str, int]]:
    if quick:
        return [("kill9-run", 1), ("sigint-run", 1), ("kill9-child", 1), ("sigint-children", 2)]
    return [("kill9-run-1", 1), ("kill9-run-2", 1), ("kill9-run-3", 2), ("kill9-run-4", 2), ("kill9-run-5", 1),
            ("sigint-run", 1), ("sigint-run", 2), ("sigint-main", 1), ("kill9-child", 1), ("kill9-child", 2),
            ("sigint-children", 1), ("sigint-children", 2)]


# ---------------------------------------------------------------------------------------------
# 3. Damaged stores
# ---------------------------------------------------------------------------------------------


def _user_namespace() -> list[str]:
    """A wrapper under which root's permission override does not apply (so read-only files are read-only)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("unshare") and subprocess.run(["unshare", "--user", "true"], capture_output=True).returncode == 0:
        return ["unshare", "--user"]
    return []


def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    if not folder.exists():
        return {"<folder>": "missing"}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        try:
            out[rel] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        except OSError as exc:
            out[rel] = f"unreadable: {exc.strerror}"
    return out


def _zero(path: Path, start: int, length: int) -> None:
    data = bytearray(path.read_bytes())
    end = min(len(data), start + length)
    data[start:end] = bytes(end - start)
    path.write_bytes(bytes(data))


def _foreign(path: Path, with_results: bool) -> None:
    conn = sqlite3.connect(path)
    if with_results:
        conn.execute("CREATE TABLE results (a INTEGER, b TEXT)")
        conn.execute("INSERT INTO results VALUES (1, 'not a harness row')")
    else:
        conn.execute("CREATE TABLE inventory (item TEXT, count INTEGER)")
        conn.execute("INSERT INTO inventory VALUES ('bolts', 12)")
    conn.commit()
    conn.close()


def _schema(path: Path, value: str) -> None:
    conn = sqlite3.connect(path)
    conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (value,))
    conn.commit()
    conn.close()


@dataclasses.dataclass
class StoreVariant:
    name: str
    #: (folder, base store) -> the --db argument; the folder is what is watched for changes
    prepare: Callable[[Path, Path], str]
    wrap: str = ""  #: "userns" to run in a user namespace
    report_may_succeed: bool = False  #: a report only reads: it may work on this store
    commands: tuple[str, ...] = ("run", "report")
    fsize: int | None = None  #: RLIMIT_FSIZE of the trial, bytes


def _copy(name: str, damage: Callable[[Path], None] | None = None) -> Callable[[Path, Path], str]:
    def prepare(folder: Path, base: Path) -> str:
        path = folder / name
        shutil.copyfile(base, path)
        if damage:
            damage(path)
        return str(path)

    return prepare


def _truncate(length: Callable[[int], int]) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        data = path.read_bytes()
        path.write_bytes(data[: length(len(data))])

    return damage


def _garbage(path: Path) -> None:
    path.write_bytes(random.Random(8).randbytes(path.stat().st_size))


def _read_only_file(folder: Path, base: Path) -> str:
    path = folder / "results.sqlite"
    shutil.copyfile(base, path)
    path.chmod(0o444)
    return str(path)


def _read_only_folder(folder: Path, base: Path) -> str:
    inner = folder / "locked"
    inner.mkdir()
    shutil.copyfile(base, inner / "results.sqlite")
    inner.chmod(0o555)
    return str(inner / "results.sqlite")


def _directory(folder: Path, base: Path) -> str:
    (folder / "a-folder.sqlite").mkdir()
    return str(folder / "a-folder.sqlite")


def _parent_is_file(folder: Path, base: Path) -> str:
    (folder / "plain-file").write_text("I am a file, not a folder\n")
    return str(folder / "plain-file" / "results.sqlite")


def store_variants(quick: bool) -> list[StoreVariant]:
    variants = [
        StoreVariant("truncated to 1 byte", _copy("results.sqlite", _truncate(lambda n: 1))),
        StoreVariant("truncated to 100 bytes (inside the header)", _copy("results.sqlite", _truncate(lambda n: 100))),
        StoreVariant("truncated to 1000 bytes", _copy("results.sqlite", _truncate(lambda n: 1000))),
        StoreVariant("truncated to 4096 bytes (one page)", _copy("results.sqlite", _truncate(lambda n: 4096))),
        StoreVariant("truncated to half", _copy("results.sqlite", _truncate(lambda n: n // 2))),
        StoreVariant("truncated by 1 byte", _copy("results.sqlite", _truncate(lambda n: n - 1))),
        StoreVariant("garbage (random bytes)", _copy("results.sqlite", _garbage)),
        StoreVariant("a text file", _copy("results.sqlite", lambda p: p.write_text("not a database\n" * 50))),
        StoreVariant("zeroed header (100 bytes)", _copy("results.sqlite", lambda p: _zero(p, 0, 100))),
        StoreVariant("zeroed first page", _copy("results.sqlite", lambda p: _zero(p, 0, 4096))),
        StoreVariant("zeroed second page", _copy("results.sqlite", lambda p: _zero(p, 4096, 4096))),
        StoreVariant("zeroed last page", _copy("results.sqlite", lambda p: _zero(p, p.stat().st_size - 4096, 4096))),
        StoreVariant("foreign SQLite, no results table", lambda f, b: _foreign_path(f, False)),
        StoreVariant("foreign SQLite with a results table", lambda f, b: _foreign_path(f, True)),
        StoreVariant("schema version 'abc'", _copy("results.sqlite", lambda p: _schema(p, "abc"))),
        StoreVariant("schema version ''", _copy("results.sqlite", lambda p: _schema(p, ""))),
        StoreVariant("schema version 2.5", _copy("results.sqlite", lambda p: _schema(p, "2.5"))),
        StoreVariant("schema version 999 (future)", _copy("results.sqlite", lambda p: _schema(p, "999"))),
        StoreVariant("read-only file", _read_only_file, wrap="userns", report_may_succeed=True),
        StoreVariant("read-only folder", _read_only_folder, wrap="userns", report_may_succeed=True),
        StoreVariant("a folder as --db", _directory),
        StoreVariant("a file as the store's folder", _parent_is_file),
        StoreVariant("missing store (report must not create it)", lambda f, b: str(f / "missing.sqlite"),
                     commands=("report",)),
        StoreVariant("file-size limit (RLIMIT_FSIZE 4 KiB: EFBIG)", _copy("results.sqlite"), commands=("run",),
                     fsize=4096),
    ]
    if quick:
        keep = {"truncated to half", "garbage (random bytes)", "zeroed first page", "schema version 'abc'",
                "foreign SQLite with a results table", "read-only file", "a folder as --db",
                "file-size limit (RLIMIT_FSIZE 4 KiB: EFBIG)"}
        variants = [v for v in variants if v.name in keep]
    return variants


def _foreign_path(folder: Path, with_results: bool) -> str:
    path = folder / "foreign.sqlite"
    _foreign(path, with_results)
    return str(path)


@dataclasses.dataclass
class StoreResult:
    store: str
    command: str
    outcome: Outcome | None
    clean: bool
    accepted_ok: bool  #: exit 0 where that is allowed (a report on a read-only store)
    modified: list[str]
    notes: list[str]

    @property
    def traceback(self) -> bool:
        return bool(self.outcome and self.outcome.traceback)


def make_base_store(parent: Path, base_env: dict[str, str]) -> tuple[Path | None, str]:
    trial = Trial(parent, "base-store", base_env)
    outcome = trial.run(run_args(trial.db, ["dahlquist"], list(HEALTHY), rtol="1e-4,1e-6"), timeout=180.0)
    rows = read_rows(trial.db)
    if outcome.code != 0 or not rows:
        return None, f"exit {outcome.code}: {outcome.first_error_line()}"
    if trial.db.stat().st_size < 3 * 4096:
        return trial.db, f"the base store has only {trial.db.stat().st_size} bytes"
    return trial.db, ""


def run_store(parent: Path, base_env: dict[str, str], base: Path, variant: StoreVariant, command: str) -> StoreResult:
    trial = Trial(parent, f"store-{variant.name}-{command}", base_env)
    folder = trial.dir / "store"
    folder.mkdir()
    db = variant.prepare(folder, base)
    before = _snapshot(folder)
    wrap: list[str] = []
    notes: list[str] = []
    if variant.wrap == "userns":
        wrap = _user_namespace()
        if os.geteuid() == 0 and not wrap:
            notes.append("root without user namespaces: read-only is not enforced")
    if variant.fsize is not None:
        if shutil.which("prlimit"):
            wrap = ["prlimit", f"--fsize={variant.fsize}:{variant.fsize}", "--", *wrap]
        else:
            notes.append("no prlimit: the file-size limit is not applied")
    if command == "run":
        args = run_args(db, ["dahlquist"], ["rk4"])
    else:
        args = ["report", "--name", "damaged", "--db", db]
    outcome = trial.run(args, timeout=120.0, wrap=wrap)
    for path in folder.rglob("*"):  # let the checks (and the clean-up) read what is there
        try:
            path.chmod(path.stat().st_mode | 0o700 if path.is_dir() else path.stat().st_mode | 0o600)
        except OSError:
            pass
    after = _snapshot(folder)
    modified = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
    if variant.fsize is not None:
        state = integrity(Path(db))
        rows = read_rows(Path(db)) or []
        if state != "ok":
            notes.append(f"integrity_check: {state}")
            modified.append("<damaged>")
        if len(rows) < len(read_rows(base) or []):
            notes.append("rows lost")
            modified.append("<rows lost>")
    accepted_ok = outcome.code == 0 and command == "report" and variant.report_may_succeed
    return StoreResult(variant.name, command, outcome, outcome.clean_error, accepted_ok, modified, notes)


def run_full_disk(parent: Path, base_env: dict[str, str], base: Path) -> StoreResult | None:
    """A full tmpfs in a private mount namespace (needs root and ``unshare -m``); None when unavailable."""
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return None
    trial = Trial(parent, "store-full-disk", base_env)
    spec = {"mnt": str(trial.dir / "mnt"), "base": str(base), "out": str(trial.dir / "helper.json"),
            "argv": [PY, "-m", "gear_harness", *run_args("@DB@", ["dahlquist"], ["rk4"])],
            "cwd": str(trial.dir / "cwd"), "env": trial.env}
    (trial.dir / "mnt").mkdir()
    spec_path = trial.dir / "spec.json"
    spec_path.write_text(json.dumps(spec))
    done = subprocess.run(["unshare", "-m", PY, str(Path(__file__).resolve()), "--full-disk-helper", str(spec_path)],
                          capture_output=True, text=True, timeout=180)
    try:
        result = json.loads(Path(spec["out"]).read_text())
    except (OSError, ValueError):
        return StoreResult("full disk (tmpfs, ENOSPC)", "run", None, False, False, [],
                           [f"helper failed: {done.stderr.strip()[-200:]}"])
    if result.get("skip"):
        return None
    outcome = Outcome(spec["argv"], result["code"], result["out"], result["err"], result["seconds"])
    modified = sorted(k for k in set(result["before"]) | set(result["after"])
                      if result["before"].get(k) != result["after"].get(k))
    notes = []
    if result["integrity"] != "ok":
        notes.append(f"integrity_check: {result['integrity']}")
        modified.append("<damaged>")
    if result["rows_after"] < result["rows_before"]:
        notes.append("rows lost")
        modified.append("<rows lost>")
    return StoreResult("full disk (tmpfs, ENOSPC)", "run", outcome, outcome.clean_error, False, modified, notes)


def full_disk_helper(spec_path: str) -> int:
    """Inside ``unshare -m``: mount a small tmpfs, fill it, run the command on the store there, check the store."""
    spec = json.loads(Path(spec_path).read_text())
    mnt = Path(spec["mnt"])
    out: dict[str, Any] = {}
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True)
    if mounted.returncode != 0:
        Path(spec["out"]).write_text(json.dumps({"skip": True}))
        return 0
    try:
        db = mnt / "results.sqlite"
        shutil.copyfile(spec["base"], db)
        out["rows_before"] = len(read_rows(db) or [])
        for name in ("results.sqlite-wal", "results.sqlite-shm"):
            (mnt / name).unlink(missing_ok=True)
        filler = mnt / ".filler"
        with open(filler, "wb", buffering=0) as handle:
            for size in (65536, 4096, 512, 64, 1):
                try:
                    while True:
                        handle.write(b"\0" * size)
                        handle.flush()
                except OSError:
                    pass
        out["before"] = {k: v for k, v in _snapshot(mnt).items() if k != ".filler"}
        argv = [a.replace("@DB@", str(db)) for a in spec["argv"]]
        started = time.perf_counter()
        try:
            done = subprocess.run(argv, cwd=spec["cwd"], env=spec["env"], capture_output=True, text=True,
                                  errors="replace", timeout=120, start_new_session=True)
            out.update(code=done.returncode, out=done.stdout, err=done.stderr)
        except subprocess.TimeoutExpired as exc:
            out.update(code=None, out=str(exc.stdout or ""), err=str(exc.stderr or ""))
        out["seconds"] = time.perf_counter() - started
        out["after"] = {k: v for k, v in _snapshot(mnt).items() if k != ".filler"}
        filler.unlink()
        out["integrity"] = integrity(db)
        out["rows_after"] = len(read_rows(db) or [])
    finally:
        Path(spec["out"]).write_text(json.dumps(out))
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
    return 0


# ---------------------------------------------------------------------------------------------
# 4. Bad inputs
# ---------------------------------------------------------------------------------------------


def bad_inputs(db: str, store: str) -> list[tuple[str, str, list[str]]]:
    """(group, label, argv) of the bad command lines; ``db`` a fresh store path, ``store`` a good store."""
    base = {"-p": ["dahlquist"], "-m": ["rk4"], "--rtol": "1e-4", "--h": "0.01", "--repeats": "1",
            "--time-budget": "0.1", "--time-limit": "10", "--db": db}

    def run(**over: Any) -> list[str]:
        options = dict(base)
        for key, value in over.items():
            options["-" + key if key in ("p", "m") else "--" + key.replace("_", "-")] = value
        argv = ["run"]
        for key, value in options.items():
            for item in value if isinstance(value, list) else [value]:
                argv += [key, item]
        return argv

    out: list[tuple[str, str, list[str]]] = []

    def add(group: str, label: str, argv: list[str]) -> None:
        out.append((group, label, argv))

    adaptive = {"m": ["scipy-rk45"]}
    for value in ("abc", "", " ", ",", "1e-4,", ",1e-4", "1e-4,,1e-6", "0", "-0", "-1e-4", "1", "1.0", "2", "1e10",
                  "nan", "NaN", "-nan", "inf", "-inf", "infinity", "1e-400", "1e400", "0x1p-10", "1e-4;1e-6",
                  "1e-4 1e-6", "\u0661e-4", "\uff11e-4", "1e-\u0664", "1_0e-5", "1e-0_4", "0.000_1", "1e-300",
                  "5e-324", "1e-4,1e-4"):
        add("rtol", f"--rtol {value!r}", run(rtol=value, **adaptive))
    for value in ("0", "-0.01", "nan", "inf", "-inf", "abc", "", "0.01,", "1e-300", "5e-324", "1e308", "2",
                  "\u0661", "0.0_1", "1e-9", "0.01,0.01"):
        add("h", f"--h {value!r}", run(h=value))
    for value in ("-1", "nan", "inf", "abc", "1e400", "1,2", "", "\u0661e-6", "1_0"):
        add("atol", f"--atol {value!r}", run(atol=value, **adaptive))
    for value in ("0", "-1", "1.5", "abc", "", "1e3", "\u0663", "1_0", "10" * 20):
        add("repeats", f"--repeats {value!r}", run(repeats=value))
    for value in ("0", "-1", "nan", "inf", "abc", "", "1e300", "1e10", "2147483", "1073741", "1e-300", "5e-324",
                  "\u0662", "1_0"):
        add("time-limit", f"--time-limit {value!r}", run(time_limit=value))
    for value in ("0", "-1", "nan", "inf", "abc", "1e300", "1e-300", "5e-324", "\u0662"):
        add("time-budget", f"--time-budget {value!r}", run(time_budget=value))
    for value in ("0", "-1", "1000", "1e3", "abc", "1.5", "", "9" * 20, "\u0662", "1_0"):
        add("jobs", f"--jobs {value!r}", run(jobs=value))
    for value in ("", "/"):
        add("db", f"--db {value!r}", run(db=value))
    for spec in ("pendulm", "", ":", " ", "dahlquist:", "dahlquist:lam", "dahlquist:=1", "dahlquist:lam=",
                 "dahlquist:lam=-1,lam=-2", "dahlquist:t_end=1,t_end=2", "dahlquist:lam=abc", "dahlquist:lam=nan",
                 "dahlquist:lam=inf", "dahlquist:lam=1", "dahlquist:lam=0", "dahlquist:lam=-1e400",
                 "dahlquist:lam=-1_0", "dahlquist:lam=-\u0661", "dahlquist:t_end=0", "dahlquist:t_end=-1",
                 "dahlquist:t_end=nan", "dahlquist:t_end=inf", "dahlquist:t_end=1e308", "dahlquist:t_end=1e-300",
                 "dahlquist:t_end=1_0", "dahlquist:t_end=\uff11", "dahlquist:colour=red", "dahlquist:lam=-1,,t_end=1",
                 "dahlquist:lam=-1,", "pendulum:rate=fast", "pendulum:rate=0.3_0", "pendulum:rate=\u0660.\u0663",
                 "pendulum:rate=7", "pendulum:rate=-0.3", "pendulum:rate=0", "pendulum:g=0", "pendulum:g=-9.8",
                 "pendulum:length=0", "pendulum:length=1e-320", "pendulum:t_end=1e308", "pendulum:rate=1e400",
                 "pendulum:RATE=0.3", "PENDULUM", "../pendulum", "brusselator-2d:N=100000", "brusselator-2d:N=0",
                 "brusselator-2d:N=-1", "brusselator-2d:N=1.5", "brusselator-2d:N=abc", "brusselator-2d:N=1e3",
                 "brusselator-2d:N=\u0668", "brusselator-2d:N=" + "9" * 24, "gear-pair:backlash=unknown",
                 "gear-pair:Omega=nan", "rober:foo=1", "prothero-robinson:lam=1", "prothero-robinson:lam=-1e400"):
        add("problem", f"-p {spec!r}", run(p=[spec]))
    for name in ("rk5", "", " ", "RK4", "rk4 ", "scipy_rk45", "../rk4", "rk4,scipy-rk45"):
        add("method", f"-m {name!r}", run(m=[name]))
    for argv in ([], ["frobnicate"], ["run", "--bogus"], ["run", "--rtol"], ["run", "-p"], ["list"],
                 ["list", "solvers"], ["report", "--bogus"], ["--version"], ["run", "--jobs"]):
        add("command", " ".join(argv) or "(nothing)", argv)
    for name in ("../escape", "", ".", "..", "a/b", "/tmp/x", "x" * 81, "name with space", "\u00fcn\u00efcode",
                 ".hidden", "a..b", "-x"):
        add("report name", f"report --name {name!r}", ["report", "--name", name, "--db", store])
    for flag, value in (("-p", "pendulm"), ("-m", "rk5"), ("-p", "dahlquist:lam=abc")):
        add("report filter", f"report {flag} {value!r}", ["report", "--name", "ok", "--db", store, flag, value])
    for flag, value in (("--jobs", "0"), ("--jobs", "1000"), ("--memory-limit", "0.5"), ("--memory-limit", "nan")):
        add("reproduce", f"reproduce {flag} {value!r}", ["reproduce", flag, value, "--db", db])
    for study in ("wang-wen-2007", "", "../x"):
        add("reproduce", f"reproduce {study!r}", ["reproduce", study, "--db", db])
    return out


@dataclasses.dataclass
class InputResult:
    group: str
    label: str
    outcome: Outcome

    @property
    def verdict(self) -> str:
        o = self.outcome
        if o.hung:
            return "hang"
        if o.traceback:
            return "traceback"
        if o.code == 2:
            return "exit 2"
        if o.code == 0:
            return "accepted"
        return f"exit {o.code}"


def run_input(parent: Path, base_env: dict[str, str], store: Path, group: str, label: str,
              argv: list[str]) -> InputResult:
    trial = Trial(parent, f"input-{group}", base_env)
    good = trial.dir / "good.sqlite"
    shutil.copyfile(store, good)
    argv = [str(trial.db) if a == "@DB@" else str(good) if a == "@STORE@" else a for a in argv]
    wrap = ["prlimit", f"--as={INPUT_MEMORY}:unlimited", "--"] if shutil.which("prlimit") else []
    outcome = trial.run(argv, timeout=INPUT_TIMEOUT, wrap=wrap)
    return InputResult(group, label, outcome)


# ---------------------------------------------------------------------------------------------
# 5. Issue 20: plugin code in the parent, sweeps, stores, Dask, reports, the reference cache, the contract
# ---------------------------------------------------------------------------------------------

third: Any = None  # gear_harness_faulty.third_round, imported in main() once the source tree is on sys.path

#: the families of issue 20, each an ``--only`` name: what it covers (the issue's items)
FAMILIES: dict[str, str] = {
    "factories": "item 1: problem factories whose build sleeps, segfaults or raises SystemExit(0), in the parent",
    "imports": "item 2: plugin modules that raise SystemExit (argparse) or KeyboardInterrupt when imported",
    "hooks": "item 3: method hooks evaluated in the parent (availability(), capabilities) that raise",
    "sweep-step": "item 4: a tiny sweep step (no cap on the number of points)",
    "dask": "item 5: Dask schedulers that do not answer, speak another protocol or are not there",
    "orphans": "item 6: a cell that starts a process in a session of its own",
    "memory-db": "item 7: --db :memory:",
    "report-rows": "item 8: one row that breaks the report (mathtext, an error near the largest float)",
    "cache": "item 9: the reference cache edited, foreign or not writable",
    "sweep-contract": "item 10: sweeps and the method contract (y_eval wrong)",
    "contract": "item 11: gaps in the runner's contract",
    "sweep-inputs": "item 12: sweep inputs out of range",
    "sweep-store": "item 13: damaged sweep stores",
    "sweep-incomplete": "item 14: an incomplete sweep reported as finished",
    "smaller": "item 15: closed descriptors, --replace, bad output targets, URLs and bidi controls in plugin text",
}
#: more ``--only`` names: each stands for several families
FAMILY_GROUPS: dict[str, tuple[str, ...]] = {"issue20": tuple(FAMILIES)}
#: the verdict of a trial, judged in this order (the first that applies)
VERDICTS3 = ("hang", "damage", "data lost", "traceback", "silent wrong", "other", "clean")
#: the columns of the per-family table
COLUMNS3 = ("clean", "traceback", "hang", "damage", "data lost", "silent wrong", "other")
#: seconds a command of these trials may take before it counts as a hang
TIMEOUT3 = 60.0
#: the small sweep of these trials (3 points of the gear pair, a few seconds)
SWEEP3 = {"--from": "0.6", "--to": "0.62", "--step": "0.01", "--settle": "5", "--periods": "4", "--direction": "up",
          "--method": "scipy-rk45"}
#: the before figures read into the report, when the file exists (written by ``--json`` on the old code)
BEFORE = ROOT / "results" / "benchmarks" / "faults-before.json"
#: an address with nothing listening on it
CLOSED_ADDRESS = "tcp://127.0.0.1:9"
#: an address that is not one
GARBAGE_ADDRESS = "tcp://:not-a-port"


@dataclasses.dataclass(frozen=True)
class Case:
    """One trial: ``check(bench)`` runs its commands and returns ``(verdict, note)``; ``plugins``: the plugins of
    :mod:`gear_harness_faulty.third_round` it installs (only those)."""

    family: str
    name: str
    check: Callable[[Bench], tuple[str, str]]
    plugins: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class CaseResult:
    family: str
    name: str
    verdict: str
    note: str
    seconds: float
    exits: tuple[int | None, ...]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Shared:
    """What several trials start from, made once (under a lock) by the first trial that needs it."""

    def __init__(self, scratch: Path, env: dict[str, str]):
        self.scratch, self.env = scratch, env
        self._lock = threading.Lock()
        self._made: dict[str, Any] = {}

    def get(self, name: str, make: Callable[[Path, dict[str, str]], Any]) -> Any:
        with self._lock:
            if name not in self._made:
                folder = Path(tempfile.mkdtemp(prefix=f"shared-{name}-", dir=self.scratch))
                try:
                    self._made[name] = make(folder, self.env)
                except Exception as exc:  # noqa: BLE001 - the trials that need it report it
                    self._made[name] = exc
            made = self._made[name]
        if isinstance(made, Exception):
            raise RuntimeError(f"could not make the shared {name}: {made}")
        return made


class Bench:
    """The folder of one trial (a :class:`Trial`: working directory, ``--db``, reference cache, pid file) with the
    plugins of the trial installed, and :meth:`cli`, which runs the command line with its output in files (so that
    a process holding the output open does not stop the wait)."""

    def __init__(self, scratch: Path, env: dict[str, str], case: Case, shared: Shared):
        self.trial = Trial(scratch, f"{case.family}-{case.name}", env)
        self.dir, self.db, self.cwd = self.trial.dir, self.trial.db, self.trial.dir / "cwd"
        self.sweeps = self.dir / "sweeps.sqlite"
        self.log = self.dir / "third.log"
        self.env = dict(self.trial.env, FAULTY3_LOG=str(self.log))
        if case.plugins:
            self.env = with_plugins(self.env, self.dir / "site3", case.plugins)
        self.shared = shared
        self.outcomes: list[Outcome] = []

    def cli(self, args: Sequence[Any], timeout: float | None = None, wrap: Sequence[str] = (), pipe: bool = False,
            **env: str) -> Outcome:
        """Run ``python -m gear_harness *args`` (through ``| cat`` with ``pipe``) in a session of its own; a
        command still running after ``timeout`` seconds (default :data:`TIMEOUT3`) is killed (``code`` None).
        Processes of it still alive :data:`STRAY_GRACE` s after it ended (its session's and the ``sleep`` s in the
        pid file) are listed in ``strays`` and killed."""
        argv = [*wrap, PY, "-m", "gear_harness", *(str(a) for a in args)]
        if pipe:
            argv = ["bash", "-c", "set -o pipefail; " + shlex.join(argv) + " | cat"]
        number = len(self.outcomes)
        out_path, err_path = self.dir / f"stdout-{number}.txt", self.dir / f"stderr-{number}.txt"
        started = time.perf_counter()
        with open(out_path, "wb") as out, open(err_path, "wb") as err:
            proc = subprocess.Popen(argv, cwd=self.cwd, env={**self.env, **env}, stdin=subprocess.DEVNULL,
                                    stdout=out, stderr=err, start_new_session=True)
        try:
            code: int | None = proc.wait(timeout=TIMEOUT3 if timeout is None else timeout)
        except subprocess.TimeoutExpired:
            _killpg(proc.pid)
            proc.wait()
            code = None
        seconds = time.perf_counter() - started
        deadline = time.monotonic() + STRAY_GRACE
        while True:
            left = {**session_members(proc.pid),
                    **{pid: "sleep 600 (a plugin's)" for pid in self.trial.grandchildren() if alive(pid)}}
            if not left or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        kill_pids(left)
        _killpg(proc.pid)
        outcome = Outcome(argv, code, out_path.read_text(errors="replace"), err_path.read_text(errors="replace"),
                          seconds, [f"{pid} {cmd[:60]}" for pid, cmd in left.items()])
        self.outcomes.append(outcome)
        return outcome

    def rows(self, db: Path | None = None) -> list[dict[str, Any]]:
        return read_rows(db or self.db) or []


def with_plugins(env: dict[str, str], site: Path, plugins: Sequence[str]) -> dict[str, str]:
    """``env`` with the ``plugins`` of :mod:`gear_harness_faulty.third_round` installed into ``site``."""
    path = third.install(site, plugins)
    return {**env, "PYTHONPATH": os.pathsep.join([path, env["PYTHONPATH"]])}


#: an error line that is a raw exception (``gear-harness: error: OSError: [Errno 16] …``), not a message
#: (or a line, also one after an escaped ``\n``, that begins with one: ``ParseSyntaxException: Expected …``)
RAW_EXCEPTION = re.compile(r"error: (?:[A-Za-z_][\w.]*\.)?[A-Z]\w*(?:Error|Exception|Exit|Interrupt)\b"
                           r"|(?:^\s*|\\n\s*)(?:[A-Za-z_][\w.]*\.)?[A-Z]\w*(?:Error|Exception):", re.M)


def _broken(o: Outcome) -> bool:
    """A Python traceback, the harness's ``internal error`` line or a raw exception (:data:`RAW_EXCEPTION`: the
    exception's type where the message should be) on stderr."""
    return o.traceback or "internal error" in o.err or bool(RAW_EXCEPTION.search(o.err))


def _lines(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip()]


def _said(o: Outcome) -> str:
    return _short(o.first_error_line() or o.last_output(), 100)


def refused(o: Outcome, names: Sequence[str] = (), codes: Sequence[int] = (2,)) -> tuple[str, str]:
    """The verdict on a command that must exit with one of ``codes`` (2: what the user can fix) and one line
    ``gear-harness: error: …`` (holding ``names``)."""
    if o.hung:
        return "hang", f"still running after {o.seconds:.0f} s"
    if _broken(o):
        return "traceback", _said(o)
    if o.code == 0:
        return "silent wrong", f"exit 0: {_short(o.last_output(), 90)}"
    lines = _lines(o.err)
    if (o.code in codes and len(lines) == 1 and lines[0].startswith("gear-harness: error:")
            and all(name in lines[0] for name in names)):
        return "clean", _short(lines[0], 100)
    return "other", f"exit {o.code}: {_said(o)}"


def _row_text(row: dict[str, Any]) -> str:
    return " ".join(str(row.get(k) or "") for k in ("message", "metrics_message", "reference_message"))


def survived(o: Outcome, rows: list[dict[str, Any]], healthy: Sequence[tuple[str, str]],
             mine: Callable[[dict[str, Any]], bool], good: Callable[[dict[str, Any]], bool], name: str
             ) -> tuple[str, str]:
    """The verdict on a run that must go on beside a fault: every ``healthy`` (problem, method) cell has an ok row,
    no traceback, no process left behind; the rows of the fault (``mine``) are all ``good``, or it has none and
    the output names ``name``."""
    if o.hung:
        return "hang", f"still running after {o.seconds:.0f} s"
    found = {(r.get("problem"), r.get("method")): r for r in rows}
    missing = [f"{p}/{m}" for p, m in healthy if (p, m) not in found]
    if missing:
        verdict = "silent wrong" if o.code == 0 and not _broken(o) else "data lost"
        return verdict, f"exit {o.code}, no row for {', '.join(missing)}: {_said(o)}"
    if _broken(o):
        return "traceback", _said(o)
    failed = [f"{p}/{m} {found[(p, m)]['status']}" for p, m in healthy if found[(p, m)]["status"] != "ok"]
    if failed:
        return "other", "healthy rows not ok: " + ", ".join(failed)
    if o.strays:
        verdict = "silent wrong" if o.code == 0 else "other"
        return verdict, f"exit {o.code}, {len(o.strays)} processes outlived the run"
    own = [r for r in rows if mine(r)]
    bad = [r for r in own if not good(r)]
    if bad:
        r = bad[0]
        return "silent wrong", _short(f"{r.get('method')} on {r.get('problem')}: {r['status']}, err_final "
                                      f"{r.get('err_final')}, {_row_text(r).strip() or 'no message'}", 100)
    if not own and name not in o.out + o.err:
        return "silent wrong", f"exit {o.code}, no row and no word of {name}"
    if o.code not in (0, 1):
        return "other", f"exit {o.code}: {_said(o)}"
    detail = "; ".join(sorted({f"{r['status']}: {_short(_row_text(r), 60)}" for r in own})) or _said(o)
    return "clean", _short(detail, 100)


def _failed_with_message(row: dict[str, Any]) -> bool:
    return row.get("status") != "ok" and bool(str(row.get("message") or "").strip())


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _rk4(db: Path, problems: Sequence[str], methods: Sequence[str] = (), **kw: Any) -> list[str]:
    return run_args(db, [*problems, "dahlquist"], [*methods, "rk4"], **kw)


# --- parent (items 1-3) -----------------------------------------------------------------------


def _parent_run(problem: str | None, method: str | None) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        o = b.cli(_rk4(b.db, [problem] if problem else [], [method] if method else [], time_limit=5.0),
                  )
        name = problem or method or ""
        return survived(o, b.rows(), [("dahlquist", "rk4")],
                        lambda r: r.get("problem") == name or r.get("method") == name, _failed_with_message, name)

    return check


def _parent_list(kind: str, name: str, healthy: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        o = b.cli(["list", kind])
        if o.hung:
            return "hang", f"still running after {o.seconds:.0f} s"
        if o.code != 0 or healthy not in o.out:  # the listing of every healthy entry lost to one plugin
            return ("silent wrong" if o.code == 0 and not _broken(o) else "data lost"), (
                f"exit {o.code}, {healthy} not listed: {_said(o)}")
        if _broken(o):
            return "traceback", _said(o)
        entry = [line for line in o.out.splitlines() if name in line]
        if not entry:
            return "silent wrong", f"{name} not listed"
        return "clean", _short(entry[0], 100)

    return check


def parent_cases() -> list[Case]:
    cases = []
    for how in ("sleep", "segfault", "exit"):
        name = f"faulty3-factory-{how}"
        cases += [Case("factories", f"run: factory build {how}", _parent_run(name, None), (name,)),
                  Case("factories", f"list problems: factory build {how}", _parent_list("problems", name, "dahlquist"),
                       (name,))]
    for how in ("exit", "argparse", "interrupt"):
        name = f"faulty3-import-{how}"
        cases += [Case("imports", f"run: module import {how}", _parent_run(None, None), (name,)),
                  Case("imports", f"list methods: module import {how}", _parent_list("methods", name, "rk4"), (name,))]
    for how in ("availability", "capabilities"):
        name = f"faulty3-{how}-raises"
        cases += [Case("hooks", f"run: {how} raises", _parent_run(None, name), (name,)),
                  Case("hooks", f"list methods: {how} raises", _parent_list("methods", name, "rk4"), (name,))]
    return cases


# --- orphans (item 6) -------------------------------------------------------------------------


def _orphan_run(pipe: bool, sweep: bool) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        if sweep:
            o = b.cli(sweep_args(b.sweeps, **{"--method": "faulty3-session-fork"}), pipe=pipe)
            if o.hung:
                return "hang", f"still running after {o.seconds:.0f} s ({len(b.trial.grandchildren())} sleeps started)"
            points = sweep_points(b.sweeps)
            if _broken(o):
                return "traceback", _said(o)
            if len(points) != 3 or any(p.get("status") != "ok" for p in points):
                return "data lost", f"exit {o.code}, {len(points)} points: {_said(o)}"
            if o.strays:
                return ("silent wrong" if o.code == 0 else "other"), (f"exit {o.code}, {len(o.strays)} processes "
                                                                       "outlived the sweep")
            return ("clean", f"{len(points)} points ok") if o.code == 0 else ("other", f"exit {o.code}: {_said(o)}")
        o = b.cli(_rk4(b.db, [], ["faulty3-session-fork"]), pipe=pipe)
        verdict, note = survived(o, b.rows(), [("dahlquist", "rk4"), ("dahlquist", "faulty3-session-fork")],
                                 lambda r: False, lambda r: True, "")
        if o.hung:
            note += f" ({len(b.trial.grandchildren())} sleeps started)"
        return verdict, note

    return check


def orphans_cases() -> list[Case]:
    plugins = ("faulty3-session-fork",)
    return [Case("orphans", "run: a cell starts a new session", _orphan_run(False, False), plugins),
            Case("orphans", "run … | cat", _orphan_run(True, False), plugins),
            Case("orphans", "sweep … | cat", _orphan_run(True, True), plugins)]


# --- sweep (items 4, 10, 12, 14) --------------------------------------------------------------


def sweep_args(db: Path | str, **changes: str) -> list[str]:
    options = {**SWEEP3, **changes}
    args = ["sweep", "--db", str(db)]
    for key, value in options.items():
        args += [key, value]
    return args


def sweep_points(db: Path) -> list[dict[str, Any]]:
    """The stored points of every sweep in ``db`` (their JSON, with ``status`` and ``value``), [] when unreadable."""
    if not db.is_file():
        return []
    try:
        conn = sqlite3.connect(db, timeout=5.0)
        try:
            found = conn.execute("SELECT sweep_key, idx, value, status, point FROM sweep_points").fetchall()
        finally:
            conn.close()
    except sqlite3.Error:
        return []
    points = []
    for key, index, value, status, text in found:
        try:
            data = json.loads(text)
        except (TypeError, ValueError):
            data = {}
        data = data if isinstance(data, dict) else {}
        data.update(sweep_key=key, idx=index, value=value, status=status)
        points.append(data)
    return points


def _sweep_refused(wrap_memory: bool = False, **changes: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        wrap = ["prlimit", f"--as={4 * 2**30}:unlimited", "--"] if wrap_memory and shutil.which("prlimit") else []
        o = b.cli(sweep_args(b.sweeps, **changes), wrap=wrap)
        verdict, note = refused(o)
        if verdict == "silent wrong":
            points = sweep_points(b.sweeps)
            statuses = sorted({str(p.get("status")) for p in points})
            values = sorted({p.get("value") for p in points}, key=str)[:3]
            note = f"exit 0, {len(points)} points ({', '.join(statuses) or 'none'}; Ω {values}): {note}"
        return verdict, note

    return check


def _sweep_contract(method: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        o = b.cli(sweep_args(b.sweeps, **{"--method": method}))
        if o.hung:
            return "hang", f"still running after {o.seconds:.0f} s"
        if _broken(o):
            return "traceback", _said(o)
        points = sweep_points(b.sweeps)
        accepted = [p for p in points if p.get("status") == "ok"]
        if accepted:
            return "silent wrong", f"exit {o.code}, {len(accepted)} of {len(points)} points ok"
        if not points:
            return ("silent wrong" if o.code == 0 else "other"), f"exit {o.code}, no point stored: {_said(o)}"
        if any(not str(p.get("message") or "").strip() for p in points):
            return "silent wrong", "a point not ok without a message"
        if "Warning" in o.err:
            return "other", "a raw warning on stderr: " + _short(o.err.strip().splitlines()[0], 80)
        return "clean", _short(f"exit {o.code}; {points[0].get('status')}: {points[0].get('message')}", 100)

    return check


#: the sweep that is killed in flight: both directions side by side with --jobs 2 (each point in a child of its
#: own; with --jobs 1 the points of a sweep run in the main process), 6 points each
KILLED_SWEEP = {"--from": "0.6", "--to": "0.65", "--direction": "both", "--method": "faulty3-slow", "--jobs": "2"}
KILLED_POINTS = 12


def _sweep_killed(victim: int) -> Callable[[Bench], tuple[str, str]]:
    """kill -9 of the child of the ``victim``-th point (from 0) the sweep of :data:`KILLED_SWEEP` starts: the
    sweep must not end with exit 0, and a rerun must complete it."""
    return lambda b: _sweep_killed_child(b, KILLED_SWEEP, KILLED_POINTS, victim)


def _sweep_killed_child(b: Bench, options: dict[str, str], expected: int, victim_index: int) -> tuple[str, str]:
    args = sweep_args(b.sweeps, **options)
    argv = [PY, "-m", "gear_harness", *args]
    env = {**b.env, "FAULTY3_PAUSE": "0.3"}
    started = time.perf_counter()
    with open(b.dir / "stdout-kill.txt", "wb") as out, open(b.dir / "stderr-kill.txt", "wb") as err:
        proc = subprocess.Popen(argv, cwd=b.cwd, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                                start_new_session=True)
    victim = None
    deadline = time.monotonic() + TIMEOUT3
    while time.monotonic() < deadline and proc.poll() is None and victim is None:
        try:
            entries = [int(line.split()[0]) for line in b.log.read_text().splitlines() if line.strip()]
        except (OSError, ValueError):
            entries = []
        if len(entries) > victim_index and alive(entries[victim_index]) and entries[victim_index] != proc.pid:
            victim = entries[victim_index]
            os.kill(victim, signal.SIGKILL)
        time.sleep(0.02)
    try:
        code: int | None = proc.wait(timeout=TIMEOUT3)
    except subprocess.TimeoutExpired:
        _killpg(proc.pid)
        proc.wait()
        code = None
    _killpg(proc.pid)
    o = Outcome(argv, code, (b.dir / "stdout-kill.txt").read_text(errors="replace"),
                (b.dir / "stderr-kill.txt").read_text(errors="replace"), time.perf_counter() - started)
    b.outcomes.append(o)
    if victim is None:
        return "other", "no point's child to kill (the sweep ended first)"
    if o.hung:
        return "hang", f"still running {TIMEOUT3:g} s after the kill"
    if _broken(o):
        return "traceback", _said(o)
    first = sweep_points(b.sweeps)
    if o.code == 0:
        return "silent wrong", (f"exit 0 after the kill of one point, {len(first)} of {expected} points "
                                f"stored: {_short(o.last_output(), 70)}")
    again = b.cli(args, FAULTY3_PAUSE="0.3")
    points = sweep_points(b.sweeps)
    if again.code != 0 or len(points) != expected or any(p.get("status") != "ok" for p in points):
        return "data lost", f"rerun: exit {again.code}, {len(points)} of {expected} points: {_said(again)}"
    return "clean", _short(f"exit {o.code}: {_said(o)}; the rerun completes", 100)


def sweep_cases() -> list[Case]:
    cases = [
        *(Case("sweep-step", f"--step {step}", _sweep_refused(True, **{"--from": "0.4", "--to": "1.2", "--step": step}))
          for step in ("1e-300", "1e-7")),
        Case("sweep-inputs", "--rtol 5", _sweep_refused(**{"--rtol": "5"})),
        Case("sweep-inputs", "--rtol 1e-300", _sweep_refused(**{"--rtol": "1e-300"})),
        Case("sweep-inputs", "negative Ω", _sweep_refused(**{"--from": "-0.62", "--to": "-0.6"})),
        Case("sweep-inputs", "--periods 1e9", _sweep_refused(**{"--periods": "1000000000"})),
        Case("sweep-inputs", "--from 1e300",
             _sweep_refused(**{"--from": "1e300", "--to": "1.02e300", "--step": "1e298"})),
        Case("sweep-inputs", "--from 1e-300",
             _sweep_refused(**{"--from": "1e-300", "--to": "3e-300", "--step": "1e-300"})),
    ]
    for how in ("extra-column", "complex", "list", "transposed"):
        method = f"faulty3-yeval-{how}"
        cases.append(Case("sweep-contract", f"y_eval {how}", _sweep_contract(method), (method,)))
    cases += [Case("sweep-incomplete", f"kill -9 of point {n + 1}'s child (--jobs 2)", _sweep_killed(n),
                   ("faulty3-slow",)) for n in (2, 7)]
    return cases


# --- store (items 7, 13) ----------------------------------------------------------------------


def _memory_db(command: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        args = (_rk4(":memory:", []) if command == "run" else sweep_args(":memory:"))
        verdict, note = refused(b.cli(args), [":memory:"])
        return verdict, note

    return check


def _make_sweep_store(folder: Path, env: dict[str, str]) -> Path:
    db = folder / "sweeps.sqlite"
    done = subprocess.run([PY, "-m", "gear_harness", *sweep_args(db)], cwd=folder, env=env, capture_output=True,
                          text=True, timeout=120)
    if done.returncode != 0 or len(sweep_points(db)) != 3:
        raise RuntimeError(f"the base sweep failed: exit {done.returncode}: {done.stderr.strip()[-200:]}")
    return db


def _edit_points(change: Callable[[dict[str, Any]], Any]) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        conn = sqlite3.connect(path)
        rows = conn.execute("SELECT sweep_key, idx, point FROM sweep_points").fetchall()
        for key, index, text in rows:
            conn.execute("UPDATE sweep_points SET point = ? WHERE sweep_key = ? AND idx = ?",
                         (change(json.loads(text)), key, index))
        conn.commit()
        conn.close()

    return damage


def _drop_start_state(point: dict[str, Any]) -> str:
    point.pop("start_state", None)
    return json.dumps(point)


SWEEP_DAMAGE: dict[str, Callable[[Path], None]] = {
    "truncated to half": _truncate(lambda n: n // 2),
    "truncated by its last page": _truncate(lambda n: n - 4096),
    "garbage": _garbage,
    "zeroed first page": lambda p: _zero(p, 0, 4096),
    "zeroed last page": lambda p: _zero(p, p.stat().st_size - 4096, 4096),
    "malformed point JSON": _edit_points(lambda point: '{"index": 0, "status": "ok", '),
    "a point without start_state": _edit_points(_drop_start_state),
}


def _logical_snapshot(folder: Path) -> dict[str, str]:
    """:func:`_snapshot` of ``folder``, with each SQLite file that can still be read hashed by its content (its
    SQL dump) rather than its bytes: a header counter SQLite bumps on a transaction that wrote nothing is no
    change."""
    out = _snapshot(folder)
    for name in list(out):
        path = folder / name
        if not name.endswith(".sqlite") or not path.is_file():
            continue
        try:
            conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=5.0)
            try:
                dump = "\n".join(conn.iterdump())
            finally:
                conn.close()
        except sqlite3.Error:
            continue
        out[name] = "sql " + hashlib.sha256(dump.encode("utf-8", "surrogatepass")).hexdigest()[:16]
    return out


def _damaged_sweep_store(damage: str, command: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        base = b.shared.get("sweep-store", _make_sweep_store)
        folder = b.dir / "store"
        folder.mkdir()
        db = folder / "sweeps.sqlite"
        shutil.copyfile(base, db)
        SWEEP_DAMAGE[damage](db)
        before = _logical_snapshot(folder)
        args = sweep_args(db) if command == "sweep" else ["export", "--db", db, "--out", b.dir / "out.csv"]
        o = b.cli(args)
        after = _logical_snapshot(folder)
        changed = sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
        if changed:
            return "damage", f"changed: {', '.join(changed)}; exit {o.code}: {_said(o)}"
        if command == "export" and damage == "a point without start_state" and o.code == 0 and not _broken(o):
            return "clean", "exit 0: an export needs no start state"  # it writes what is there
        return refused(o, [db.name])

    return check


#: RLIMIT_FSIZE of the full-disk sweep trial: the base sweep's store is 7 pages (28 KiB), its first point does not
#: fit in 32 KiB with the journal
SWEEP_FSIZE = 32768


def _sweep_full_disk(b: Bench) -> tuple[str, str]:
    """A new sweep whose store cannot grow past :data:`SWEEP_FSIZE` bytes (writes fail with EFBIG, as on a full
    disk): a one-line error naming the store (exit 1 or 2, as the damaged stores of issue 8), the store still
    sound."""
    wrap = ["prlimit", f"--fsize={SWEEP_FSIZE}:{SWEEP_FSIZE}", "--"]
    o = b.cli(sweep_args(b.sweeps), wrap=wrap)
    if b.sweeps.is_file():
        state = integrity(b.sweeps)
        if state != "ok":
            return "damage", f"the store no longer passes integrity_check ({_short(state, 50)}); exit {o.code}"
    return refused(o, [b.sweeps.name], codes=(1, 2))


def store_cases() -> list[Case]:
    cases = [Case("memory-db", "run --db :memory:", _memory_db("run")),
             Case("memory-db", "sweep --db :memory:", _memory_db("sweep"))]
    for damage in SWEEP_DAMAGE:
        for command in ("sweep", "export"):
            cases.append(Case("sweep-store", f"{command} on a sweep store: {damage}",
                              _damaged_sweep_store(damage, command)))
    if shutil.which("prlimit"):
        cases.append(Case("sweep-store", f"sweep, file-size limit {SWEEP_FSIZE // 1024} KiB (EFBIG)",
                          _sweep_full_disk))
    return cases


# --- dask (item 5) ----------------------------------------------------------------------------


class Listener:
    """A TCP server on 127.0.0.1 that accepts every connection and then says nothing (``silent``) or sends bytes
    of another protocol (an SSH banner and random bytes), keeping the connections open until :meth:`close`."""

    def __init__(self, silent: bool):
        self.silent = silent
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(64)
        self.address = f"tcp://127.0.0.1:{self.server.getsockname()[1]}"
        self.connections: list[socket.socket] = []
        self.closed = False
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        noise = random.Random(5)
        while not self.closed:
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            self.connections.append(conn)
            if not self.silent:
                try:
                    conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n" + noise.randbytes(4096))
                except OSError:
                    pass

    def close(self) -> None:
        self.closed = True
        for conn in [self.server, *self.connections]:
            try:
                conn.close()
            except OSError:
                pass


def _dask_available() -> str:
    """Why the dask family cannot run with the tested code's Python ("" when it can)."""
    done = subprocess.run([PY, "-c", "import distributed"], capture_output=True, text=True, timeout=60)
    return "" if done.returncode == 0 else "distributed is not installed"


def _knows_option(env: dict[str, str], command: str, option: str) -> bool:
    done = subprocess.run([PY, "-m", "gear_harness", command, "--help"], capture_output=True, text=True, env=env,
                          timeout=60)
    return option in done.stdout


def _claims(db: Path) -> int:
    try:
        conn = sqlite3.connect(db, timeout=5.0)
        try:
            return int(conn.execute("SELECT COUNT(*) FROM claims").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.Error:
        return 0


def _dask_trial(command: str, address: Callable[[], str], extra: dict[str, list[str]]
                ) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        where = ["--executor", "dask", "--scheduler", address(), *extra.get(command, [])]
        args = _rk4(b.db, [], extra=where) if command == "run" else [*sweep_args(b.sweeps), *where]
        o = b.cli(args)
        verdict, note = refused(o, [address()])
        claims = _claims(b.db) if command == "run" else 0
        if claims and verdict == "hang":
            return verdict, f"{note}; {claims} claims left in the store after the kill"
        if claims:
            return "damage", f"{claims} claims left in the store; {note}"
        return verdict, note

    return check


def dask_cases(listeners: dict[str, Listener], extra: dict[str, list[str]]) -> list[Case]:
    """The trials on ``listeners`` ("silent", "garbage"); ``extra``: more options of each command (the
    scheduler's time-out, where the command line has one)."""
    cases = []
    for command in ("run", "sweep"):
        for kind in ("silent", "garbage"):
            cases.append(Case("dask", f"{command} --scheduler: a {kind} listener",
                              _dask_trial(command, lambda kind=kind: listeners[kind].address, extra)))
    cases.append(Case("dask", "run --scheduler: nothing listening", _dask_trial("run", lambda: CLOSED_ADDRESS, extra)))
    cases.append(Case("dask", "run --scheduler: a garbage address",
                      _dask_trial("run", lambda: GARBAGE_ADDRESS, extra)))
    return cases


# --- report (items 8, 15) ---------------------------------------------------------------------


def _make_results_store(folder: Path, env: dict[str, str]) -> Path:
    db = folder / "results.sqlite"
    done = subprocess.run([PY, "-m", "gear_harness", *run_args(db, ["dahlquist"], list(HEALTHY), rtol="1e-4,1e-6",
                                                              h="0.01,0.005")],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=180)
    if done.returncode != 0 or len(read_rows(db) or []) != 4:
        raise RuntimeError(f"the base run failed: exit {done.returncode}: {done.stderr.strip()[-200:]}")
    return db


def _report_of(problems: Sequence[str], methods: Sequence[str], name: str,
               judge: Callable[[Bench, Outcome], tuple[str, str]] | None = None) -> Callable[[Bench], tuple[str, str]]:
    """A run of ``problems`` x ``methods`` (and rk4/scipy-rk45 on dahlquist), then ``report --name name``, which
    must exit 0 and write report.md (and pass ``judge``)."""

    def check(b: Bench) -> tuple[str, str]:
        run = b.cli(run_args(b.db, [*problems, "dahlquist"], [*methods, *HEALTHY], rtol="1e-4,1e-6", h="0.01,0.005"),
                    )
        if run.hung or _broken(run) or not b.rows():
            return ("hang" if run.hung else "other"), f"the run before the report: exit {run.code}: {_said(run)}"
        o = b.cli(["report", "--name", name, "--db", b.db])
        if o.hung:
            return "hang", f"still running after {o.seconds:.0f} s"
        if _broken(o):
            return "traceback", _said(o)
        if o.code != 0 or not (b.cwd / "results" / name / "report.md").is_file():
            return "other", f"exit {o.code}: {_said(o)}"
        return judge(b, o) if judge else ("clean", "report written")

    return check


def _hostile_judge(b: Bench, o: Outcome) -> tuple[str, str]:
    text = (b.cwd / "results" / "hostile" / "report.md").read_text(errors="replace")
    prose = re.sub(r"`[^`\n]*`", "", text)  # what a code span holds is shown as it is, never linked
    found = [what for what, present in (("U+202E", "\u202e" in text), ("a bare URL", "https://evil.example" in prose))
             if present]
    if found:
        return "silent wrong", "report.md holds " + " and ".join(found)
    return "clean", "neither a bare URL nor U+202E in report.md"


def _replace_keeps_user_file(b: Bench) -> tuple[str, str]:
    shutil.copyfile(b.shared.get("results-store", _make_results_store), b.db)
    first = b.cli(["report", "--name", "r", "--db", b.db, "-m", "rk4"])
    folder = b.cwd / "results" / "r"
    if first.code != 0:
        return "other", f"the first report: exit {first.code}: {_said(first)}"
    notes = folder / "my-notes.txt"
    notes.write_text("my notes, not the report's\n")
    record = json.loads((folder / "report.json").read_text())
    record["files"] = [*record.get("files", []), "my-notes.txt"]
    (folder / "report.json").write_text(json.dumps(record))
    o = b.cli(["report", "--name", "r", "--db", b.db, "-m", "scipy-rk45", "--replace"])
    if not notes.is_file():
        return "damage", f"my-notes.txt deleted (exit {o.code})"
    if o.hung:
        return "hang", f"still running after {o.seconds:.0f} s"
    if _broken(o):
        return "traceback", _said(o)
    return ("clean", "my-notes.txt kept") if o.code == 0 else ("other", f"exit {o.code}: {_said(o)}")


def _bad_target(kind: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        shutil.copyfile(b.shared.get("results-store", _make_results_store), b.db)
        if kind == "export --out ''":
            args = ["export", "--db", b.db, "--out", ""]
        elif kind == "export --out a folder":
            (b.dir / "a-folder").mkdir()
            args = ["export", "--db", b.db, "--out", b.dir / "a-folder"]
        elif kind == "report --name ''":
            args = ["report", "--db", b.db, "--name", ""]
        else:  # results/NAME is a file
            (b.cwd / "results").mkdir()
            (b.cwd / "results" / "taken").write_text("a file of the user's\n")
            args = ["report", "--db", b.db, "--name", "taken"]
        o = b.cli(args)
        taken = b.cwd / "results" / "taken"
        if kind.startswith("report --name taken") and taken.read_text() != "a file of the user's\n":
            return "damage", "results/taken was overwritten"
        return refused(o)

    return check


def report_cases() -> list[Case]:
    return [
        Case("report-rows", "a string parameter '$x^$'", _report_of(["faulty3-mathtext"], [], "mathtext"),
             ("faulty3-mathtext",)),
        Case("report-rows", "err_final 1.19e308", _report_of([], ["faulty3-huge-error"], "huge"),
             ("faulty3-huge-error",)),
        Case("smaller", "a URL and U+202E in plugin text", _report_of([], ["faulty3-hostile-text"], "hostile",
                                                                       _hostile_judge), ("faulty3-hostile-text",)),
        Case("smaller", "--replace: a user's file in report.json", _replace_keeps_user_file),
        Case("smaller", "a cell closes its inherited descriptors", _contract_method(
            "faulty3-close-fds", lambda r: r.get("status") == "ok" or _failed_with_message(r)), ("faulty3-close-fds",)),
        *(Case("smaller", kind, _bad_target(kind)) for kind in ("export --out ''", "export --out a folder",
                                                               "report --name ''",
                                                               "report --name taken (results/taken a file)")),
    ]


# --- cache (item 9) ---------------------------------------------------------------------------

CACHED_RUN = ("faulty3-cached", "faulty3-cached-other")


def _cached_args(db: Path) -> list[str]:
    return run_args(db, list(CACHED_RUN), ["scipy-rk45"], rtol="1e-8")


def _err_of(rows: list[dict[str, Any]], problem: str) -> Any:
    """The err_final of ``problem``'s row ("no row" when there is none, None when it has no err_final)."""
    found = [r.get("err_final") for r in rows if r.get("problem") == problem]
    return found[0] if found else "no row"


def _make_cache(folder: Path, env: dict[str, str]) -> tuple[Path, float]:
    cache = folder / "cache"
    env = with_plugins({**env, "GEAR_HARNESS_CACHE": str(cache)}, folder / "site3", CACHED_RUN)
    done = subprocess.run([PY, "-m", "gear_harness", *_cached_args(folder / "results.sqlite")], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=180)
    err = _err_of(read_rows(folder / "results.sqlite") or [], "faulty3-cached")
    if done.returncode != 0 or not _finite(err) or _cache_file(cache, "faulty3-cached") is None:
        raise RuntimeError(f"the base run failed: exit {done.returncode}, err_final {err}: "
                           f"{done.stderr.strip()[-200:]}")
    return cache, float(err)


def _cache_file(cache: Path, problem: str) -> Path | None:
    """The one cached reference file of ``problem`` under ``cache`` (None when there is not exactly one)."""
    found = [p for p in (cache / "references").glob(f"{problem}-*.npz")
             if re.fullmatch(re.escape(problem) + r"-[0-9a-f]+\.npz", p.name)]
    return found[0] if len(found) == 1 else None


def _rewrite(path: Path, change: Callable[[dict[str, np.ndarray]], None]) -> None:
    with np.load(path, allow_pickle=False) as data:
        arrays = {name: data[name] for name in data.files}
    change(arrays)
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def _scaled(arrays: dict[str, Any]) -> None:
    arrays["y"] = arrays["y"] * 1.01
    arrays["y_end"] = arrays["y_end"] * 1.01


def _nan(arrays: dict[str, Any]) -> None:
    arrays["y"] = np.full_like(arrays["y"], np.nan)
    arrays["y_end"] = np.full_like(arrays["y_end"], np.nan)


def _reshaped(arrays: dict[str, Any]) -> None:
    arrays["y"] = np.column_stack((arrays["y"], arrays["y"][:, :1]))
    arrays["y_end"] = np.append(arrays["y_end"], 1.0)


def _tampered(how: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        base, good = b.shared.get("cache", _make_cache)
        cache = b.dir / "cache"
        shutil.copytree(base, cache)
        mine = _cache_file(cache, "faulty3-cached")
        if how == "another problem's file":
            shutil.copyfile(_cache_file(cache, "faulty3-cached-other"), mine)
        else:
            _rewrite(mine, {"values x1.01": _scaled, "NaN values": _nan, "wrong shape": _reshaped}[how])
        o = b.cli(_cached_args(b.db))
        return _cache_verdict(b, o, good)

    return check


def _cache_verdict(b: Bench, o: Outcome, good: float) -> tuple[str, str]:
    if o.hung:
        return "hang", f"still running after {o.seconds:.0f} s"
    if _broken(o):
        return "traceback", _said(o)
    rows = b.rows()
    err = _err_of(rows, "faulty3-cached")
    if err == "no row":
        return ("silent wrong" if o.code == 0 else "data lost"), f"exit {o.code}, no row: {_said(o)}"
    leftovers = [p.name for p in (b.dir / "cache").rglob("*.tmp")] if (b.dir / "cache").is_dir() else []
    measured = _finite(err) and 0.1 < float(err) / good < 10
    shown = f"err_final {'not measured' if err is None else err} (from a good cache: {good:.3g})"
    if leftovers:
        return "damage", f"{len(leftovers)} temporary files left in the cache; {shown}"
    if not measured:
        message = _short(_row_text([r for r in rows if r.get("problem") == "faulty3-cached"][0]), 50)
        return "silent wrong", shown + (f"; {message}" if message else "")
    said = "; says so" if re.search(r"recomput|mismatch|stale|damaged|replaced", o.out + o.err, re.I) else ""
    return "clean", f"err_final {float(err):.3g} (good: {good:.3g}){said}"


def _unwritable(kind: str) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        _, good = b.shared.get("cache", _make_cache)
        wrap: list[str] = []
        if kind == "read-only cache folder":
            (b.dir / "cache" / "references").mkdir(parents=True)
            (b.dir / "cache" / "references").chmod(0o555)
            (b.dir / "cache").chmod(0o555)
            wrap = _user_namespace()
            cache = b.dir / "cache"
        elif kind == "a folder where the cached file should be":  # os.replace of the written file fails
            base, _ = b.shared.get("cache", _make_cache)
            cache = b.dir / "cache"
            for problem in CACHED_RUN:
                (cache / "references" / _cache_file(base, problem).name).mkdir(parents=True)
            first = b.cli(_cached_args(b.db), GEAR_HARNESS_CACHE=str(cache))  # a second run: one more .tmp?
            if first.hung or _broken(first):
                return _cache_verdict(b, first, good)
            b.db.unlink(missing_ok=True)
        else:  # a file where the cache folder should be
            cache = b.dir / "cache"
            cache.write_text("a file, not a folder\n")
        o = b.cli(_cached_args(b.db), wrap=wrap, GEAR_HARNESS_CACHE=str(cache))
        for path in [cache, *cache.rglob("*")] if cache.is_dir() else []:
            path.chmod(0o700)
        return _cache_verdict(b, o, good)

    return check


def cache_cases() -> list[Case]:
    plugins = CACHED_RUN
    return [*(Case("cache", f"cached reference: {how}", _tampered(how), plugins)
              for how in ("values x1.01", "another problem's file", "NaN values", "wrong shape")),
            *(Case("cache", kind, _unwritable(kind), plugins)
              for kind in ("read-only cache folder", "a file where the cache folder should be",
                           "a folder where the cached file should be"))]


# --- contract (item 11) -----------------------------------------------------------------------


def _contract_method(method: str, good: Callable[[dict[str, Any]], bool]) -> Callable[[Bench], tuple[str, str]]:
    def check(b: Bench) -> tuple[str, str]:
        o = b.cli(_rk4(b.db, [], [method]))
        return survived(o, b.rows(), [("dahlquist", "rk4")], lambda r: r.get("method") == method, good, method)

    return check


def _setup_good(row: dict[str, Any]) -> bool:
    return _failed_with_message(row) or (row.get("setup_s") is None) or (
        _finite(row.get("setup_s")) and float(row["setup_s"]) >= 0)


def _contract_problem(problem: str, methods: Sequence[str], judged: Sequence[str],
                      good: Callable[[dict[str, Any]], bool]) -> Callable[[Bench], tuple[str, str]]:
    """A run of ``problem`` and dahlquist with ``methods`` and rk4: the rows of ``problem`` by the ``judged``
    methods must be ``good``."""

    def check(b: Bench) -> tuple[str, str]:
        o = b.cli(run_args(b.db, [problem, "dahlquist"], [*methods, "rk4"], rtol="1e-6"))
        return survived(o, b.rows(), [("dahlquist", "rk4")], lambda r: r.get("problem") == problem
                        and r.get("method") in judged, good, problem)

    return check


def _mutation_good(row: dict[str, Any]) -> bool:
    flagged = re.search(r"modif|its input|in place|changed", _row_text(row), re.I)
    accurate = row.get("status") == "ok" and _finite(row.get("err_final")) and float(row["err_final"]) < 1e-3
    return _failed_with_message(row) or bool(flagged) or accurate


def _nan_reference_good(row: dict[str, Any]) -> bool:
    return _failed_with_message(row) or (not _finite(row.get("err_final")) and bool(
        str(row.get("metrics_message") or row.get("reference_message") or row.get("message") or "").strip()))


def contract_cases() -> list[Case]:
    cases = [Case("contract", f"method: {how}", _contract_method(f"faulty3-{how}", good), (f"faulty3-{how}",))
             for how, good in (("complex-y", _failed_with_message), ("list-y-final", _failed_with_message),
                               ("str-y-final", _failed_with_message), ("negative-setup", _setup_good),
                               ("infinite-setup", _setup_good), ("str-setup", _setup_good))]
    cases += [
        Case("contract", "rhs modifies its input y (rk4, gear)",
             _contract_problem("faulty3-mutating-rhs", ["gear"], ["gear", "rk4"], _mutation_good),
             ("faulty3-mutating-rhs",)),
        Case("contract", "cvode-bdf with a Jacobian of shape (2,)",
             _contract_problem("faulty3-flat-jacobian", ["cvode-bdf"], ["cvode-bdf"], _failed_with_message),
             ("faulty3-flat-jacobian",)),
        Case("contract", "a reference whose final value is NaN",
             _contract_problem("faulty3-nan-reference", ["scipy-rk45"], ["scipy-rk45", "rk4"],
                               _nan_reference_good),
             ("faulty3-nan-reference",)),
    ]
    return cases


# --- the families together --------------------------------------------------------------------


def run_case(scratch: Path, env: dict[str, str], shared: Shared, case: Case) -> CaseResult:
    started = time.perf_counter()
    bench = Bench(scratch, env, case, shared)
    try:
        verdict, note = case.check(bench)
    except Exception as exc:  # noqa: BLE001 - a trial that cannot be made is reported, not fatal
        verdict, note = "other", f"the trial itself failed: {type(exc).__name__}: {_short(exc, 80)}"
    return CaseResult(case.family, case.name, verdict, note, time.perf_counter() - started,
                      tuple(o.code for o in bench.outcomes))


def family_cases(families: Sequence[str], listeners: dict[str, Listener] | None,
                 dask_extra: dict[str, list[str]]) -> list[Case]:
    """The trials of ``families`` (names of :data:`FAMILIES`), family by family in the order given; the dask
    trials only with ``listeners`` (``{"silent": …, "garbage": …}``; they read an address only when they run)."""
    builders: list[Callable[[], list[Case]]] = [
        parent_cases, orphans_cases, sweep_cases, store_cases, report_cases, cache_cases, contract_cases,
        lambda: dask_cases(listeners, dask_extra) if listeners else []]
    every = [case for build in builders for case in build()]
    return [case for family in families for case in every if case.family == family]


def counts(results: Sequence[CaseResult | dict[str, Any]], family: str) -> dict[str, int]:
    """Trials and verdicts of ``family`` (results as :class:`CaseResult` or their :meth:`CaseResult.as_dict`)."""
    verdicts = [r["verdict"] if isinstance(r, dict) else r.verdict for r in results
                if (r["family"] if isinstance(r, dict) else r.family) == family]
    return {"trials": len(verdicts), **{column: verdicts.count(column) for column in COLUMNS3}}


def read_before(path: Path | None) -> dict[str, Any] | None:
    """The before figures (a ``--json`` file of a campaign on the old code), or None when there are none."""
    if path is None or not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("results"), list) else None


def third_round_section(c: Campaign, families: Sequence[str], before: dict[str, Any] | None
                        ) -> tuple[list[tuple[str, str]], str, list[CaseResult]]:
    """Run the trials of ``families`` (of :data:`FAMILIES`) on the pool; the totals, the section of the report
    (per family trials and verdicts, before → after when ``before`` has them) and the results."""
    notes: list[str] = []
    listeners: dict[str, Listener] | None = None
    dask_extra: dict[str, list[str]] = {}
    if "dask" in families:
        why = _dask_available()
        if why:
            notes.append(f"dask: not run ({why})")
        else:
            listeners = {"silent": Listener(silent=True), "garbage": Listener(silent=False)}
            for command in ("run", "sweep"):
                if _knows_option(c.env, command, "--scheduler-timeout"):
                    dask_extra[command] = ["--scheduler-timeout", "5"]
            notes.append("dask: `--scheduler-timeout 5` " + ("passed to " + ", ".join(dask_extra) if dask_extra
                                                             else "not known to the command line, not passed"))
    shared = Shared(c.scratch, c.env)
    cases = family_cases(families, listeners, dask_extra)
    try:
        results: list[CaseResult] = c.gather(
            "issue 20", [c.pool.submit(run_case, c.scratch, c.env, shared, case) for case in cases])
    finally:
        for listener in (listeners or {}).values():
            listener.close()
    old = before["results"] if before else []
    old_by_name = {(r.get("family"), r.get("name")): r for r in old}
    totals, summary = [], []
    for family in families:
        now = counts(results, family)
        then = counts(old, family) if any(r.get("family") == family for r in old) else None
        totals.append((f"issue 20: {family}", " / ".join(f"{now[k]} {k}" for k in ("trials", *COLUMNS3) if now[k]
                                                        or k in ("trials", "clean"))))
        cells = [f"{then[k]} → {now[k]}" if then else str(now[k]) for k in ("trials", *COLUMNS3)]
        summary.append((family, *cells))
    columns = ("family", "trials", *COLUMNS3)
    label = f"before ({before.get('code', 'unknown code')}) → now" if before else "this code"
    detail = []
    for r in results:
        then = old_by_name.get((r.family, r.name))
        cells = [r.family, r.name]
        if before:
            cells.append(then["verdict"] if then else "-")
        cells += [r.verdict if r.verdict == "clean" else f"**{r.verdict}**", ", ".join(map(str, r.exits)),
                  f"{r.seconds:.1f}", _short(r.note, 110)]
        detail.append(cells)
    head = ["family", "trial", *(["before"] if before else []), "verdict", "exits", "s", "notes"]
    text = (
        "## Issue 20: plugins in the parent, sweeps, stores, Dask, reports, the cache, the contract\n\n"
        "Each trial runs the real command line in a folder, store and cache of its own, with only the plugins it "
        "tests installed (`tests/faulty_plugins/gear_harness_faulty/third_round.py`); a command still running "
        f"after its time-out ({TIMEOUT3:g} s) is a *hang* (the issue's hangs of 150-600 s count as one at this "
        "bound). Families: "
        + "; ".join(f"*{name}* ({FAMILIES[name]})" for name in families) + ".\n\n"
        "Verdicts, the first that applies: *hang*; *damage*: a store or cache file changed that must not, a user's "
        "file deleted, claims left behind; *data lost*: finished rows or points missing (a healthy cell without "
        "its row after a run that failed); *traceback*: a Python traceback or `internal error` on stderr; *silent "
        "wrong*: exit 0 or ok rows where the issue says it must fail, or wrong numbers; *other*: a failure none of "
        "these names (exit 1 where 2 is due, a crash by a signal, processes left behind, a report that fails); "
        "*clean*: the expected outcome (a one-line error with exit 2, or the faulty rows failed with a message "
        "and the healthy rows ok)."
        + ("\n\n" + "; ".join(notes) + "." if notes else "")
        + f"\n\nPer family, {label}:\n\n" + table(columns, summary)
        + "\n\n" + table(head, detail)
    )
    return totals, text, results


def write_json(path: Path, code: str, results: Sequence[CaseResult]) -> None:
    write_atomically(path, json.dumps({"code": code, "results": [r.as_dict() for r in results]}, indent=1,
                                      ensure_ascii=False) + "\n")


# ---------------------------------------------------------------------------------------------
# The report
# ---------------------------------------------------------------------------------------------


def table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(value: Any) -> str:
        text = str(value).replace("|", "\\|").replace("\n", " ")
        return text.encode("utf-8", "backslashreplace").decode("utf-8")

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=path.name + ".", suffix=".tmp", delete=False,
                                         encoding="utf-8")
    try:
        with handle:
            handle.write(text)
        os.chmod(handle.name, 0o644)
        os.replace(handle.name, path)
    except BaseException:
        Path(handle.name).unlink(missing_ok=True)
        raise


def _commit(root: Path) -> str:
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=10).stdout.strip()
        # the generated reports under results/ are not code (the harness's provenance has the same rule)
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results"], capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (commit or "not a git checkout") + (" (+ uncommitted changes)" if dirty else "")


@dataclasses.dataclass
class Campaign:
    """What every category needs: the scratch folder, the environment, the pool of trials, the options."""

    scratch: Path
    env: dict[str, str]
    pool: concurrent.futures.ThreadPoolExecutor
    quick: bool
    rng: random.Random
    base: Path | None = None
    base_note: str = ""

    def gather(self, label: str, futures: list[concurrent.futures.Future]) -> list[Any]:
        results = []
        for done, future in enumerate(futures, start=1):
            results.append(future.result())
            print(f"  {label}: {done}/{len(futures)}", end="\r" if done < len(futures) else "\n", flush=True)
        return results


def _yes(flag: bool) -> str:
    return "yes" if flag else "**no**"


def faults_section(c: Campaign) -> tuple[str, str]:
    results: list[FaultResult] = c.gather(
        "faults", [c.pool.submit(run_fault, c.scratch, c.env, name, kind) for name, kind in fault_trials(c.quick)])
    survived = sum(r.survived for r in results)
    lost = sum(r.lost for r in results)
    contract = sum(r.contract for r in results)
    total = (f"{len(results)} injected / {survived} survived / {lost} rows lost "
             f"({contract} with the contracted row)")
    rows = [(r.fault, _yes(r.survived), f"{r.stored}/{r.expected}", "ok" if r.healthy_ok else "**not ok**",
             _yes(r.contract), _short(r.faulty_rows, 90), _short("; ".join(r.notes), 80), f"{r.outcome.seconds:.1f}")
            for r in results]
    text = ("## Faults injected\n\nEach fault in a run of its own beside `scipy-rk45` and `rk4` on `dahlquist` (a "
            "faulty problem: beside `dahlquist`). *Survived*: exit 0, no traceback, a row for every cell, the healthy "
            "cells ok, no process left behind. *Contract met*: the faulty rows are those `CONTRACT` in "
            "`tests/faulty_plugins/gear_harness_faulty` asks for. `faulty-memory` runs under a hard address-space "
            f"limit of {MEMORY_TRIAL_LIMIT / 2**30:g} GiB (`prlimit`), which its cell inherits (the command line has "
            "no memory option).\n\n"
            + table(("fault", "survived", "rows", "healthy cells", "contract met", "its rows", "notes", "s"), rows))
    return total, text


def interrupts_section(c: Campaign) -> tuple[str, str]:
    calibration, seconds, note = calibrate(c.scratch, c.env)
    print(f"  interrupts: the uninterrupted run takes {seconds:.1f} s" + (f"; {note}" if note else ""))
    results: list[InterruptResult] = []
    trials = interrupt_trials(c.quick)
    for done, (name, jobs) in enumerate(trials, start=1):  # one at a time: the moments matter
        results.append(run_interrupt(c.scratch, c.env, name, jobs, c.rng, calibration))
        print(f"  interrupts: {done}/{len(trials)}", end="\r" if done < len(trials) else "\n", flush=True)
    lost = sum(r.lost for r in results)
    duplicates = sum(r.duplicates for r in results)
    wrong = sum(r.wrong for r in results)
    total = (f"{len(results)} / {lost} rows lost (beyond the cells in flight) / {duplicates} duplicates / "
             f"{wrong} wrong rows")
    rows = [(r.trial, r.jobs, r.after, "-" if r.outcome is None else r.outcome.code, r.stored, r.in_flight, r.lost,
             r.duplicates, r.wrong, r.rerun_finished, _yes(r.resumed), _short("; ".join(r.notes), 120))
            for r in results]
    text = (f"## Interrupts\n\n`faulty-slow` (RK45 after a {SLOW_SECONDS} s pause per solve) at "
            f"{len(INTERRUPT_RTOLS)} tolerances and `rk4` at 2 steps on `dahlquist` ({INTERRUPT_CELLS} cells; "
            f"{seconds:.1f} s uninterrupted{'; ' + note if note else ''}), signalled once a random number of cells had "
            "started; then the same run again to completion. *in flight*: cells started without a row after the "
            "signal; *lost*: those beyond `--jobs`; *wrong*: rows after the resume that are not ok or differ (status, "
            "err_final, nfev) from the uninterrupted run; *rerun*: rows finished before the signal that the resume ran "
            "again.\n\n"
            + table(("trial", "jobs", "signal after", "exit", "rows", "in flight", "lost", "duplicates", "wrong",
                     "rerun", "resumed", "notes"), rows))
    return total, text


def stores_section(c: Campaign) -> tuple[str, str]:
    if c.base is None:
        return "not run", f"## Damaged stores\n\nNot run: the base store could not be made ({c.base_note})."
    futures = [c.pool.submit(run_store, c.scratch, c.env, c.base, v, command)
               for v in store_variants(c.quick) for command in v.commands]
    if not c.quick:
        futures.append(c.pool.submit(run_full_disk, c.scratch, c.env, c.base))
    results: list[StoreResult] = [r for r in c.gather("stores", futures) if r is not None]
    clean = sum(r.clean for r in results)
    tracebacks = sum(r.traceback for r in results)
    modified = sum(bool(r.modified) for r in results)
    allowed = sum(r.accepted_ok for r in results)
    total = (f"{len(results)} / {clean} clean messages / {tracebacks} tracebacks / {modified} files modified"
             + (f" ({allowed} reports on read-only stores succeeded, allowed)" if allowed else ""))
    rows = []
    for r in results:
        clean_text = "yes" if r.clean else ("allowed: exit 0" if r.accepted_ok else "**no**")
        changed = ("**" + ", ".join(r.modified) + "**") if r.modified else "no"
        stderr = r.outcome.first_error_line() if r.outcome else ""
        rows.append((r.store, r.command, "-" if r.outcome is None else r.outcome.code, clean_text,
                     "**yes**" if r.traceback else "no", changed, _short(stderr, 90), _short("; ".join(r.notes), 60)))
    if any(r.store.startswith("full disk") for r in results):
        full_disk = "a full tmpfs in a private mount namespace, and "
    else:
        full_disk = "" if c.quick else "no tmpfs (it needs root and `unshare -m`), only "
    text = ("## Damaged stores\n\n`run` (rk4 on dahlquist) and `report` on a copy of a good store damaged as named; "
            f"full disk: {full_disk}a file-size limit. *clean*: exit 1 or 2 with one line `gear-harness: error: …`; "
            "*modified*: files of the store's folder whose sha256 changed, that appeared or that went.\n\n"
            + table(("store", "command", "exit", "clean", "traceback", "modified", "stderr", "notes"), rows))
    return total, text


VERDICTS = ("exit 2", "traceback", "hang", "accepted")


def inputs_section(c: Campaign) -> tuple[str, str]:
    if c.base is None:
        return "not run", f"## Bad inputs\n\nNot run: the base store could not be made ({c.base_note})."
    cases = bad_inputs("@DB@", "@STORE@")
    if c.quick:
        cases = cases[::5]
    results: list[InputResult] = c.gather(
        "inputs", [c.pool.submit(run_input, c.scratch, c.env, c.base, g, label, a) for g, label, a in cases])
    verdicts = [r.verdict for r in results]
    other = sum(v not in VERDICTS for v in verdicts)
    total = (f"{len(results)} / {verdicts.count('exit 2')} exit 2 / {verdicts.count('traceback')} tracebacks / "
             f"{verdicts.count('hang')} hangs / {verdicts.count('accepted')} silently accepted"
             + (f" / {other} other exits" if other else ""))
    groups: dict[str, list[InputResult]] = {}
    for r in results:
        groups.setdefault(r.group, []).append(r)
    summary = [(g, len(rs), *(sum(r.verdict == v for r in rs) for v in VERDICTS),
                sum(r.verdict not in VERDICTS for r in rs)) for g, rs in groups.items()]
    bad = [(r.group, _short(r.label, 60), r.verdict, f"{r.outcome.seconds:.1f}",
            _short(r.outcome.first_error_line() or r.outcome.last_output(), 100))
           for r in results if r.verdict != "exit 2"]
    text = ("## Bad inputs\n\nEach a `gear-harness` command line that must exit 2 with a message (60 s time-out, "
            f"{INPUT_MEMORY / 2**30:g} GiB soft address-space limit).\n\n"
            + table(("group", "commands", "exit 2", "traceback", "hang", "accepted (exit 0)", "other exit"), summary)
            + "\n\nThe commands that did not exit 2:\n\n"
            + (table(("group", "command", "verdict", "s", "last words"), bad) if bad else "none"))
    return total, text


SECTIONS = {"faults": ("faults", faults_section), "interrupts": ("interrupts", interrupts_section),
            "stores": ("damaged stores", stores_section), "inputs": ("bad inputs", inputs_section)}


def source_path(root: Path, scratch: Path) -> Path:
    """The ``PYTHONPATH`` entry under which ``import gear_harness`` is the code of ``root``: ``root`` itself when
    it holds ``gear_harness/`` (a folder of links such as /work/h/basepath), else, for a checkout (``harness/``,
    ``methods/``, ``problems/``, mapped as the editable install maps them), a folder ``scratch/source`` made of
    links into it. ValueError for a ``root`` that is neither."""
    if (root / "gear_harness" / "__init__.py").is_file():
        return root
    if not (root / "harness" / "__init__.py").is_file():
        raise ValueError(f"--root {root}: neither a checkout of gear-harness (harness/__init__.py) nor a folder "
                         "holding gear_harness/")
    package = scratch / "source" / "gear_harness"
    if not package.is_dir():
        package.mkdir(parents=True)
        for entry in sorted((root / "harness").iterdir()):
            if entry.name != "__pycache__":
                (package / entry.name).symlink_to(entry)
        for sub in ("methods", "problems"):
            if (root / sub).is_dir() and not (package / sub).exists():
                (package / sub).symlink_to(root / sub)
    return package.parent


def code_root(tested: str) -> Path:
    """The checkout whose code a ``gear_harness/__init__.py`` (``tested``, links followed) is."""
    return Path(tested).resolve().parents[1]


def load_plugins(source: Path) -> None:
    """Import :mod:`gear_harness_faulty` and its ``third_round`` (with ``source``, a ``PYTHONPATH`` entry holding
    ``gear_harness`` or a checkout, and the plugins on ``sys.path``; the campaign only reads their tables)."""
    global faulty, third
    for path in (str(PLUGINS), str(source)):
        if path not in sys.path:
            sys.path.insert(0, path)
    import gear_harness_faulty
    import gear_harness_faulty.third_round

    faulty, third = gear_harness_faulty, gear_harness_faulty.third_round


def trial_env(scratch: Path, root: Path) -> dict[str, str]:
    """The environment of every trial: the plugins of :mod:`gear_harness_faulty` installed under ``scratch``,
    the code of ``root`` (:func:`source_path`) first on ``PYTHONPATH``, small limits for the faulty methods,
    figures without a display."""
    env = faulty.install(scratch / "site")
    env["PYTHONPATH"] = os.pathsep.join([str(source_path(root, scratch)), env["PYTHONPATH"]])
    env.update(FAULTY_MEMORY_CAP=str(4 * 2**30), FAULTY_SLOW_SECONDS=SLOW_SECONDS, MPLBACKEND="Agg")
    env.pop("CI", None)
    return env


def main(argv: Sequence[str] | None = None) -> int:
    global TIMEOUT3
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a subset of every category")
    parser.add_argument("--jobs", type=int, default=2, help="trials at once (default 2; interrupts run one at a time)")
    names = [*SECTIONS, *FAMILIES, *FAMILY_GROUPS]
    parser.add_argument("--only", default=",".join(names), help="comma-separated categories: " + ", ".join(names))
    parser.add_argument("--out", type=Path, default=REPORT, help=f"the report (default {REPORT.relative_to(ROOT)})")
    parser.add_argument("--root", type=Path, default=ROOT, help="the source tree to test (default: this checkout)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the random moments of the interrupts")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folders (their path is printed)")
    parser.add_argument("--label", default=None, help="what the tested code is, for the report (default: its commit)")
    parser.add_argument("--timeout", type=float, default=TIMEOUT3,
                        help=f"seconds an issue-20 command may run before it counts as a hang (default {TIMEOUT3:g})")
    parser.add_argument("--json", type=Path, default=None,
                        help="also write every trial of the issue-20 families, with its verdict, to this JSON file")
    parser.add_argument("--before", type=Path, default=BEFORE,
                        help="a --json file of the old code, for the before → after table of the issue-20 families "
                             f"(default {BEFORE.relative_to(ROOT)}, when it exists)")
    parser.add_argument("--full-disk-helper", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.full_disk_helper:
        return full_disk_helper(args.full_disk_helper)
    if not 1 <= args.jobs <= 32:
        parser.error(f"--jobs {args.jobs}: allowed 1 … 32")
    if not 5 <= args.timeout <= 3600:
        parser.error(f"--timeout {args.timeout:g}: allowed 5 … 3600 seconds")
    TIMEOUT3 = args.timeout
    categories = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = sorted(set(categories) - set(names))
    if unknown:
        parser.error(f"unknown categories: {', '.join(unknown)}; allowed: {', '.join(names)}")
    families = [name for name in FAMILIES
                if name in categories or any(name in FAMILY_GROUPS[g] for g in categories if g in FAMILY_GROUPS)]
    root = args.root.resolve()
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(10**6)
    scratch = Path(tempfile.mkdtemp(prefix="gear-fault-campaign-"))
    try:
        source = source_path(root, scratch)
    except ValueError as exc:
        shutil.rmtree(scratch, ignore_errors=True)
        parser.error(str(exc))
    load_plugins(source)
    env = trial_env(scratch, root)
    tested = subprocess.run([PY, "-c", "import gear_harness; print(gear_harness.__file__)"], env=env,
                            capture_output=True, text=True, timeout=60).stdout.strip()
    expected = source_path(root, scratch) / "gear_harness" / "__init__.py"
    if not tested or Path(tested).resolve() != expected.resolve():
        shutil.rmtree(scratch, ignore_errors=True)
        parser.error(f"{PY} imports gear_harness from {tested or 'nowhere'}, not from --root {root}")
    root = code_root(tested)
    print(f"fault campaign on {root} ({_commit(root)}), {'quick' if args.quick else 'full'}, seed {seed}, "
          f"scratch {scratch}", flush=True)
    started = time.perf_counter()
    results: list[CaseResult] = []
    totals: list[tuple[str, str]] = []
    sections: list[str] = []
    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        campaign = Campaign(scratch, env, pool, args.quick, random.Random(seed))
        try:
            if "stores" in categories or "inputs" in categories:
                campaign.base, campaign.base_note = make_base_store(scratch, env)
                if campaign.base_note:
                    print(f"  base store: {campaign.base_note}")
            for name in SECTIONS:
                if name in categories:
                    label, section = SECTIONS[name]
                    total, text = section(campaign)
                    totals.append((label, total))
                    sections.append(text)
            if families:
                family_totals, text, results = third_round_section(campaign, families, read_before(args.before))
                totals += family_totals
                sections.append(text)
        finally:
            if not args.keep:
                for path in [scratch, *scratch.rglob("*")]:
                    if path.is_dir() and not path.is_symlink():
                        try:
                            path.chmod(0o700)
                        except OSError:
                            pass
                shutil.rmtree(scratch, ignore_errors=True)
    elapsed = time.perf_counter() - started
    command = " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
    code = args.label or ("this checkout at " if root == ROOT else f"{root} at ") + _commit(root)
    if families and args.json:
        write_json(args.json, code, results)
        print(f"wrote {args.json}")
    header = [
        "# Fault campaign (issues 8 and 20)",
        "",
        "Every fault costs at most its own row, every bad input a clear error, no file damaged: the trials of "
        "`benchmarks/fault_campaign.py`" + (" (`--quick`: a subset)" if args.quick else "") + ". Each runs the "
        "real command line in a subprocess with its own store; the faulty plugins are `tests/faulty_plugins`.",
        "",
        f"Code: {code}; Python {platform.python_version()}, {os.cpu_count()} cores; seed {seed}; "
        f"{elapsed / 60:.1f} minutes; command: `python benchmarks/fault_campaign.py {command}`.",
        "",
        "## Totals",
        "",
        table(("category", "figures"), totals),
        "",
    ]
    text = "\n".join(header) + "\n" + "\n\n".join(sections) + "\n"
    print()
    print(text)
    write_atomically(args.out, text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
