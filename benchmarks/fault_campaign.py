"""The fault campaign of issue 8: every fault costs at most its own row, every bad input a clear error, no file
damaged. Writes results/benchmarks/faults.md (atomically) and prints the same tables.

Usage::

    python benchmarks/fault_campaign.py              # every trial (several minutes on 2 cores)
    python benchmarks/fault_campaign.py --quick      # a subset (a minute or two)
    python benchmarks/fault_campaign.py --only faults,inputs --jobs 4 --out /tmp/faults.md
    python benchmarks/fault_campaign.py --root /tmp/other-checkout   # test another source tree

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
import shlex
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a subset of every category")
    parser.add_argument("--jobs", type=int, default=2, help="trials at once (default 2; interrupts run one at a time)")
    parser.add_argument("--only", default=",".join(SECTIONS), help="comma-separated categories: " + ", ".join(SECTIONS))
    parser.add_argument("--out", type=Path, default=REPORT, help=f"the report (default {REPORT.relative_to(ROOT)})")
    parser.add_argument("--root", type=Path, default=ROOT, help="the source tree to test (default: this checkout)")
    parser.add_argument("--seed", type=int, default=None, help="seed of the random moments of the interrupts")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folders (their path is printed)")
    parser.add_argument("--label", default=None, help="what the tested code is, for the report (default: its commit)")
    parser.add_argument("--full-disk-helper", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.full_disk_helper:
        return full_disk_helper(args.full_disk_helper)
    if not 1 <= args.jobs <= 32:
        parser.error(f"--jobs {args.jobs}: allowed 1 … 32")
    categories = [name.strip() for name in args.only.split(",") if name.strip()]
    unknown = sorted(set(categories) - set(SECTIONS))
    if unknown:
        parser.error(f"unknown categories: {', '.join(unknown)}; allowed: {', '.join(SECTIONS)}")
    root = args.root.resolve()
    for path in (str(PLUGINS), str(root)):
        if path not in sys.path:
            sys.path.insert(0, path)
    global faulty
    import gear_harness_faulty

    faulty = gear_harness_faulty
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(10**6)
    scratch = Path(tempfile.mkdtemp(prefix="gear-fault-campaign-"))
    env = faulty.install(scratch / "site")
    env["PYTHONPATH"] = os.pathsep.join([str(root), env["PYTHONPATH"]])
    env.update(FAULTY_MEMORY_CAP=str(4 * 2**30), FAULTY_SLOW_SECONDS=SLOW_SECONDS, MPLBACKEND="Agg")
    env.pop("CI", None)
    print(f"fault campaign on {root} ({_commit(root)}), {'quick' if args.quick else 'full'}, seed {seed}, "
          f"scratch {scratch}", flush=True)
    started = time.perf_counter()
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
    header = [
        "# Fault campaign (issue 8)",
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
