"""Text that crosses a boundary: into the store, into a report, onto the terminal.

A method's message or a plugin's description is foreign text. It may hold lone surrogates (a
``bytes.decode(errors="surrogateescape")`` upstream), NUL bytes or other control characters, none of
which UTF-8 files, SQLite text or a markdown table can carry safely. :func:`clean_text` is applied where
text enters the store and where it leaves it, so that one bad character never breaks a report.

Text shown to a reader (a report, a figure) passes :func:`display_text` too: a bidirectional control (U+202A-U+202E,
U+2066-U+2069, U+200E, U+200F, U+061C) can make a line read otherwise than it is stored (the "Trojan Source"
reordering), so each is shown as U+FFFD. The store keeps such text as it was given.
"""

from __future__ import annotations

import re
from typing import Any

#: C0 controls except tab and newline, DEL, the C1 controls, and surrogates (never valid alone in UTF-8)
_BAD = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\ud800-\udfff]")
REPLACEMENT = "\ufffd"
#: the bidirectional formatting characters: embeddings, overrides and isolates, and the implicit marks (LRM, RLM, ALM)
BIDI_CONTROLS = re.compile("[\u202a-\u202e\u2066-\u2069\u200e\u200f\u061c]")


def clean_text(text: str) -> str:
    """``text`` encodable as UTF-8 and free of control characters: each lone surrogate becomes U+FFFD
    (the Unicode replacement character), each NUL or other control character (tab and newline kept) too."""
    if not isinstance(text, str):
        raise TypeError(f"clean_text takes a str, not {type(text).__name__}")
    return _BAD.sub(REPLACEMENT, text)


def display_text(text: str) -> str:
    """``text`` as a reader is shown it: :func:`clean_text`, and each bidirectional control
    (:data:`BIDI_CONTROLS`) U+FFFD as well, so that no part of a line is reordered or hidden."""
    return BIDI_CONTROLS.sub(REPLACEMENT, clean_text(text))


def clean_value(value: Any) -> Any:
    """:func:`clean_text` applied to a ``str`` (and to the strings of a list, tuple or dict, keys included);
    any other value unchanged."""
    if isinstance(value, str):
        return clean_text(value)
    if isinstance(value, dict):
        return {clean_value(k): clean_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(clean_value(v) for v in value)
    return value


_WHITESPACE = re.compile(r"\s+")


def one_line(text: object) -> str:
    """``text`` as one line for a reader (a table cell, a heading, a figure label): ``""`` for None or NaN,
    each run of whitespace (newlines, tabs …) one space, then :func:`display_text`, stripped."""
    if text is None or (isinstance(text, float) and text != text) or type(text).__name__ == "NAType":
        return ""
    return display_text(_WHITESPACE.sub(" ", str(text))).strip()
