"""Issue 20, item 5: a Dask scheduler that cannot be used is an exit-2 error naming it, within a bounded time.

A server that accepts the connection and never answers (Dask's connect time-out does not bound the handshake),
one that speaks another protocol (whose first bytes Dask read as a frame length: ``MemoryError: Unable to allocate
3.01 EiB``), a refused port and a malformed address: one line naming the address, exit 2, within
``--scheduler-timeout``, before anything is stored, for ``run`` and ``sweep``. A run ended by SIGTERM releases its
claims (exit 143).
"""

from __future__ import annotations

import random
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

#: seconds the scheduler has in these tests; a hang is caught by the subprocess's own time-out
TIMEOUT = "2"
HANG = 90
RUN = ["run", "-m", "rk4", "--h", "0.01", "--repeats", "1", "--time-budget", "0.01"]
SWEEP = ["sweep", "--from", "0.4", "--to", "0.5", "--step", "0.05", "--settle", "5", "--periods", "4",
         "--direction", "up"]


class Listener:
    """A TCP server on 127.0.0.1 that accepts every connection, then says nothing (``silent``) or sends an SSH
    banner and random bytes; it keeps the connections open until closed."""

    def __init__(self, silent: bool):
        self.silent = silent
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.accepted: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted.append(conn)
            if not self.silent:
                try:
                    conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n" + random.Random(1).randbytes(4096))
                except OSError:
                    pass

    def close(self) -> None:
        self.sock.close()
        for conn in self.accepted:
            conn.close()


@pytest.fixture(params=["silent", "garbage"])
def listener(request):
    server = Listener(silent=request.param == "silent")
    yield server
    server.close()


def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """The command line in a process of its own (a hang is a failure after :data:`HANG` seconds, not a hung test)."""
    return subprocess.run([sys.executable, "-m", "gear_harness", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=HANG)


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gear-harness: error: ") and "internal error" not in lines[0], err
    return lines[0]


@pytest.mark.parametrize("command", [RUN, SWEEP], ids=["run", "sweep"])
def test_a_scheduler_that_does_not_answer_dask_is_exit_2_naming_it_before_anything_is_stored(
        tmp_path, listener, command):
    db = tmp_path / "store.sqlite"
    started = time.monotonic()
    done = _cli([*command, "--executor", "dask", "--scheduler", listener.address, "--scheduler-timeout", TIMEOUT,
                 "--db", db], tmp_path)
    line = _one_line(done.stderr)
    assert done.returncode == 2, done.stderr
    assert listener.address in line
    assert ("did not answer Dask's handshake within 2 s" in line if listener.silent
            else "does not speak Dask's protocol" in line)
    assert "EiB" not in line
    assert listener.accepted  # it was reached: the time-out bounded the wait for its answer
    assert time.monotonic() - started < HANG
    assert not db.exists()  # nothing recorded, nothing claimed


@pytest.mark.parametrize("address, said", [
    ("nonsense://x:1", "unknown address scheme"),
    ("tcp://127.0.0.1:99999", "port 99999 is not 1 to 65535"),
    ("tcp://:8786", "names no host"),
    ("tcp://127.0.0.1", "missing port"),
])
def test_a_malformed_scheduler_address_is_exit_2(tmp_path, monkeypatch, capsys, address, said):
    from gear_harness import cli

    monkeypatch.chdir(tmp_path)
    assert cli.main([*RUN, "--executor", "dask", "--scheduler", address, "--db", "store.sqlite"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert repr(address) in line and said in line
    assert list(tmp_path.iterdir()) == []


def test_a_refused_connection_fails_at_once_and_a_bad_timeout_is_refused(tmp_path, monkeypatch, capsys):
    from gear_harness import cli

    monkeypatch.chdir(tmp_path)
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    assert cli.main([*SWEEP, "--executor", "dask", "--scheduler", address, "--scheduler-timeout", "60",
                     "--db", "store.sqlite"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert address in line and "refused" in line
    for bad in ("0", "-1", "nan", "inf"):
        assert cli.main([*RUN, "--executor", "dask", "--scheduler", address, "--scheduler-timeout", bad,
                         "--db", "store.sqlite"]) == 2
        assert "scheduler-timeout" in _one_line(capsys.readouterr().err)
    for without in (["--executor", "local"], ["--executor", "dask"]):  # no scheduler to wait for
        assert cli.main([*RUN, *without, "--scheduler-timeout", "5", "--db", "store.sqlite"]) == 2
        assert "needs --executor dask --scheduler" in _one_line(capsys.readouterr().err)
    assert list(tmp_path.iterdir()) == []


def test_the_probe_itself_is_bounded(listener):
    from gear_harness.executors import SchedulerUnavailable, probe_scheduler

    started = time.monotonic()
    with pytest.raises(SchedulerUnavailable) as caught:
        probe_scheduler(listener.address, 1.0)
    assert listener.address in str(caught.value) and caught.value.exit_code == 2
    assert time.monotonic() - started < 10


def _claims(db: Path) -> int | None:
    try:
        conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            return conn.execute("SELECT COUNT(*) FROM claims").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return None


def test_sigterm_during_a_run_releases_its_claims(tmp_path):
    db = tmp_path / "store.sqlite"
    # cells of up to a million fixed steps each: long enough to be claimed and running when SIGTERM comes
    process = subprocess.Popen([sys.executable, "-m", "gear_harness", "run", "-m", "rk4", "-m", "euler",
                                "--h", "1e-5,2e-5", "--repeats", "1", "--time-limit", "300", "--db", str(db)],
                               cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 180
        while not _claims(db):
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                out, err = process.communicate()
                pytest.fail(f"no claim seen (exit {process.returncode}): {out[-300:]} {err[-600:]}")
            time.sleep(0.05)
        process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 143, (out, err)
    assert "terminated (SIGTERM)" in err
    assert _claims(db) == 0
