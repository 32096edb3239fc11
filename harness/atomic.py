"""Atomic file writing: a file, or a set of files in one folder, put in place whole or not at all.

Each file is written under a temporary name in its own folder (``.<name>.<random>.tmp``), flushed to disk,
and put onto its name with ``os.replace``; a failure at any point leaves the older files as they were and
no temporary file behind. Reports, exports, traces and the studies' figures all write through this module.

A target that cannot take a file (an empty name, a folder, a name ending in a slash, a device or a FIFO, a
folder that is a file) is :class:`TargetError` naming it, found before anything is written
(:func:`check_file_target`, :func:`check_folder_target`, and :meth:`Staged.commit` for every file of a set).
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path


class TargetError(ValueError):
    """A path a file (or a folder of files) cannot be written to, named in the message: bad input, which the
    command line reports in one line with exit code 2."""


def _shown(path: str | os.PathLike) -> str:
    return repr(os.fspath(path))


def _kind(path: Path) -> str:
    """What ``path`` is: "absent", "folder", "file" (a regular one) or "other" (a device, a FIFO, a socket, a
    broken link); "unknown" when the system will not say (the write that follows reports why)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "other" if os.path.islink(path) else "absent"
    except NotADirectoryError:
        return "absent"  # a folder above it is a file: the ancestors' check names that one
    except OSError:
        return "unknown"
    return "folder" if stat.S_ISDIR(mode) else "file" if stat.S_ISREG(mode) else "other"


def _check_ancestors(path: Path, shown: str) -> None:
    """:class:`TargetError` when the nearest existing folder above ``path`` is not a folder."""
    for ancestor in path.parents:
        kind = _kind(ancestor)
        if kind in {"file", "other"}:
            raise TargetError(f"{shown} cannot be written: {_shown(ancestor)} is a file, not a folder")
        if kind != "absent":
            return


def check_file_target(path: str | os.PathLike, what: str = "the output") -> Path:
    """``path`` as a :class:`~pathlib.Path` when a file can be put there with ``os.replace``: a name that is
    not empty and does not end in a slash, that is absent or a regular file, under folders that are folders
    (missing ones may be made). :class:`TargetError` naming ``what`` and ``path`` otherwise. Nothing is
    written."""
    text = os.fspath(path)
    shown = f"{what} {_shown(text)}"
    if not text:
        raise TargetError(f"{shown} is empty: give the name of a file to write")
    if text.endswith(("/", os.sep)) or Path(text).name in {"", ".", ".."}:
        raise TargetError(f"{shown} names a folder, where a file is wanted: give the name of a file")
    target = Path(text)
    kind = _kind(target)
    if kind == "folder":
        raise TargetError(f"{shown} is a folder, where a file is wanted: give the name of a file")
    if kind == "other":
        raise TargetError(f"{shown} exists and is not a regular file (a device, a FIFO or a broken link): "
                          "give the name of a file to write")
    _check_ancestors(target, shown)
    return target


def check_folder_target(path: str | os.PathLike, what: str = "the output folder") -> Path:
    """``path`` as a :class:`~pathlib.Path` when files can be written in it: absent (it, and the folders
    above it, may be made) or a folder, under folders that are folders. :class:`TargetError` naming ``what``
    and ``path`` otherwise. Nothing is written."""
    text = os.fspath(path)
    shown = f"{what} {_shown(text)}"
    if not text:
        raise TargetError(f"{shown} is empty: give the name of a folder")
    target = Path(text)
    if _kind(target) in {"file", "other"}:
        raise TargetError(f"{shown} is a file, not a folder: remove it or choose another name")
    _check_ancestors(target, shown)
    return target


def file_sha256(path: str | os.PathLike) -> str:
    """The SHA-256 of the file ``path`` as hex digits (read in blocks: any size)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class Staged:
    """Files written under temporary names in one folder, put in place together.

    :meth:`write` writes one file to a new temporary name beside its own (``.<name>.<random>.tmp``,
    created with the usual permissions) and records its SHA-256 (:attr:`sha256`); :meth:`commit` puts
    each onto its name with ``os.replace``, in the order written. Leaving the ``with`` block removes every
    temporary file not yet put in place: a failure before or during the commit leaves the folder's other
    files as they were, and no temporary file."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._pending: list[tuple[Path, Path]] = []
        #: the names of the files written so far, in order
        self.names: list[str] = []
        #: the SHA-256 (hex) of each file written so far, by name: what the file holds once put in place
        self.sha256: dict[str, str] = {}

    def __enter__(self) -> Staged:
        return self

    def __exit__(self, *exc: object) -> None:
        for temp, _ in self._pending:
            temp.unlink(missing_ok=True)
        self._pending = []

    def write(self, name: str, write: Callable[[Path], object]) -> None:
        """Call ``write(temporary_path)`` to make the file ``name`` (flushed to disk afterwards); when it
        raises, the temporary file is removed and ``name`` is not written (nor listed in :attr:`names`)."""
        temp = self._new_temp(name)
        try:
            write(temp)
            fd = os.open(temp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            digest = file_sha256(temp)
        except BaseException:
            temp.unlink(missing_ok=True)  # a file not made whole is never put in place
            raise
        self._pending.append((temp, self.folder / name))
        self.names.append(name)
        self.sha256[name] = digest

    def commit(self) -> None:
        """Put every file written in place, in the order written; :class:`TargetError`, putting none, when
        one of the names is taken by a folder or by anything else that is not a regular file."""
        for _, final in self._pending:
            kind = _kind(final)
            if kind in {"folder", "other"}:
                shown = "a folder" if kind == "folder" else "not a regular file"
                raise TargetError(f"{_shown(final)} is {shown}: nothing was written (remove or rename it)")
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
