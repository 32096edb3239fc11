"""Text into markdown safely: foreign text (a method's message, a plugin's description …) as a table cell,
a heading or a list item that renders as that text, a stored value as a table cell, a command as a code span.

Every text passes :func:`gear_harness.text.clean_text` (no lone surrogate, NUL or control character) and then
:func:`_inert`: no HTML, no code span, no markdown link or image, no live ``javascript:``/``vbscript:``/
``data:`` scheme. :mod:`gear_harness.report` and the studies' reports use these for every text that comes
from the store.
"""

from __future__ import annotations

import math
import re

import numpy as np

from .text import one_line

#: the longest text kept in a table cell (longer text ends in "…")
CELL_LIMIT = 300
#: URL schemes that run code or embed content when a renderer makes a link of them
_ACTIVE_SCHEME = re.compile(r"(javascript|vbscript|data):", re.IGNORECASE)


def _inert(s: str) -> str:
    """Clean one-line text as markdown that renders as that text: backslashes, pipes, backticks and
    square brackets backslash-escaped (so no link, image or code span forms, and no ``](``), ``& < >`` as
    HTML entities (no HTML, no ``<scheme:…>`` autolink), and the colon of a ``javascript:``,
    ``vbscript:`` or ``data:`` scheme written ``&#58;`` (shown as a colon, never a live scheme)."""
    s = s.replace("\\", "\\\\")
    for char in "|`[]":
        s = s.replace(char, "\\" + char)
    s = s.replace("](", "]\\(")
    s = s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _ACTIVE_SCHEME.sub(lambda m: m.group(1) + "&#58;", s)


def escape(text: object, limit: int | None = CELL_LIMIT) -> str:
    """Foreign text safe inside a markdown table cell: one line, clean (see :func:`gear_harness.text.one_line`), with no
    pipe, HTML, code span, link, image or live scheme (see :func:`_inert`); cut at ``limit`` characters
    of the text (None: never) with "…". ``""`` for None or NaN."""
    s = one_line(text)
    cut = limit is not None and len(s) > limit
    return _inert(s[:limit] if cut else s) + ("…" if cut else "")


def plain(text: object) -> str:
    """Foreign text safe as a markdown heading or list item: what :func:`escape` makes of it, uncut."""
    return escape(text, limit=None)


def cell(value: object, kind: str = "g") -> str:
    """A stored value as a table cell: ``""`` for None or NaN, ``"inf"`` for an infinite float, a float as
    ``kind`` says (``"e"``: ``.3e``, ``"g"``: ``.3g``, anything else: ``.2f``), an integer whole, and any
    other value through :func:`escape`."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (float, np.floating)):
        if math.isinf(value):
            return "inf"
        return f"{value:.3e}" if kind == "e" else f"{value:.3g}" if kind == "g" else f"{value:.2f}"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return escape(value)


def code_span(text: str) -> str:
    """``text`` (one clean line) as a markdown code span, fenced by more backticks than any run in it:
    shown literally, no link, HTML or emphasis."""
    longest = max((len(run) for run in re.findall(r"`+", text)), default=0)
    fence = "`" * (longest + 1)
    pad = " " if text.startswith("`") or text.endswith("`") else ""
    return f"{fence}{pad}{text}{pad}{fence}"
