"""What the store tests share: a folder's state, and the check that a store refuses a file and changes nothing.

Used by tests/test_store_damage.py (the results store) and tests/test_point_store.py (the sweep store): both
stores stand on one base (gear_harness.sqlite_file), so a bad file is refused the same way by each.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from gear_harness.sqlite_file import StoreError


def folder_state(folder):
    """Every file of ``folder`` with the sha256 of its bytes: what must not change."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "folder"
            for p in sorted(Path(folder).iterdir())}


def refused(opener, path, exit_code, *words, readonly=(False, True)):
    """``opener(path)`` (and read-only) raises a StoreError with ``exit_code`` whose message is one line naming
    ``path`` and holding ``words``; nothing in the folder changes. Returns the message."""
    folder = next(p for p in Path(path).parents if p.is_dir())
    before = folder_state(folder)
    message = ""
    for mode in readonly:
        with pytest.raises(StoreError) as caught:
            opener(path, readonly=mode, timeout=0.1)
        message = str(caught.value)
        assert caught.value.exit_code == exit_code, message
        assert str(path) in message and all(w in message for w in words), message
        assert "\n" not in message
        assert folder_state(folder) == before, f"readonly={mode} changed the folder"
    return message
