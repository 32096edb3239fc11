"""Atomic file writing: a file, or a set of files in one folder, put in place whole or not at all.

Each file is written under a temporary name in its own folder (``.<name>.<random>.tmp``), flushed to disk,
and put onto its name with ``os.replace``; a failure at any point leaves the older files as they were and
no temporary file behind. Reports, exports, traces and the studies' figures all write through this module.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path


class Staged:
    """Files written under temporary names in one folder, put in place together.

    :meth:`write` writes one file to a new temporary name beside its own (``.<name>.<random>.tmp``,
    created with the usual permissions); :meth:`commit` puts each onto its name with ``os.replace``, in
    the order written. Leaving the ``with`` block removes every temporary file not yet put in place: a
    failure before or during the commit leaves the folder's other files as they were, and no temporary
    file."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._pending: list[tuple[Path, Path]] = []
        #: the names of the files written so far, in order
        self.names: list[str] = []

    def __enter__(self) -> Staged:
        return self

    def __exit__(self, *exc: object) -> None:
        for temp, _ in self._pending:
            temp.unlink(missing_ok=True)
        self._pending = []

    def write(self, name: str, write: Callable[[Path], object]) -> None:
        """Call ``write(temporary_path)`` to make the file ``name`` (flushed to disk afterwards)."""
        temp = self._new_temp(name)
        self._pending.append((temp, self.folder / name))
        self.names.append(name)
        write(temp)
        fd = os.open(temp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def commit(self) -> None:
        """Put every file written in place, in the order written."""
        while self._pending:
            temp, final = self._pending[0]
            os.replace(temp, final)
            self._pending.pop(0)

    def _new_temp(self, name: str) -> Path:
        while True:
            temp = self.folder / f".{name}.{secrets.token_hex(4)}.tmp"
            try:
                os.close(os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            except FileExistsError:
                continue
            return temp


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Make the file ``path`` with ``write(temporary_path)``, then put it in place with ``os.replace``: a
    failure leaves an older file at ``path`` untouched, and no temporary file. Returns ``path``."""
    path = Path(path)
    with Staged(path.parent) as staged:
        staged.write(path.name, write)
        staged.commit()
    return path
