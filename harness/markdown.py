"""Text into markdown safely: foreign text (a method's message, a plugin's description …) as a table cell,
a heading or a list item that renders as that text, a stored value as a table cell, a command as a code span.

Every text passes :func:`gear_harness.text.one_line` (no lone surrogate, NUL, control or bidirectional control
character) and then :func:`_inert`: no HTML, no markdown link or image, no live ``javascript:``/``vbscript:``/
``data:`` scheme, and no bare URL that a renderer would make a link of (:func:`_inert`).
:mod:`gear_harness.report` and the studies' reports use these for every text that comes from the store.

Why a bare URL becomes a code span: a renderer links nothing inside a code span, whichever autolink rules it
follows (GitHub's ``www.``, ``scheme://`` and e-mail rules, or a linkify plugin's), while an entity or a
backslash in the URL is undone before some of them look (an e-mail address stays a link on GitHub however
its ``@`` is written), and a zero-width character hides in the text a reader copies. In a code span the
URL is shown, and copied, exactly as the plugin wrote it, and visibly not as a link.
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
#: what a renderer links on its own: ``scheme://…`` and ``www.…`` up to a blank, pipe, backtick or angle bracket
#: (GitHub's autolinks end at a blank or ``<``), and an e-mail address, with its ``mailto:`` or ``xmpp:`` if any.
#: A match starts only where a run of its characters starts (the look-behinds): linear in the text's length.
_BARE_URL = re.compile(r"(?<![a-z0-9+.-])(?:[a-z][a-z0-9+.-]*://|www\.)[^\s|`<>]*"
                       r"|(?<![a-z0-9._+-])(?:(?:mailto|xmpp):)?[a-z0-9._+-]+@[a-z0-9_-]+(?:\.[a-z0-9_-]+)+"
                       r"(?:/[^\s|`<>]*)?", re.IGNORECASE)


def _inert(s: str) -> str:
    """Clean one-line text as markdown that renders as that text and links nothing: each bare URL
    (:data:`_BARE_URL`) a code span (:func:`code_span`: shown as written, never a link; it holds no pipe or
    backtick, so it stays inside its table cell), the rest through :func:`_inert_text`."""
    parts, end = [], 0
    for match in _BARE_URL.finditer(s):
        parts += [_inert_text(s[end:match.start()]), code_span(match.group())]
        end = match.end()
    return "".join(parts) + _inert_text(s[end:])


def _inert_text(s: str) -> str:
    """Clean one-line text with no bare URL as markdown that renders as that text: backslashes, pipes,
    backticks and square brackets backslash-escaped (so no link, image or code span forms, and no ``](``),
    ``& < >`` as HTML entities (no HTML, no ``<scheme:…>`` autolink), and the colon of a ``javascript:``,
    ``vbscript:`` or ``data:`` scheme written ``&#58;`` (shown as a colon, never a live scheme)."""
    s = s.replace("\\", "\\\\")
    for char in "|`[]":
        s = s.replace(char, "\\" + char)
    s = s.replace("](", "]\\(")
    s = s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return _ACTIVE_SCHEME.sub(lambda m: m.group(1) + "&#58;", s)


def escape(text: object, limit: int | None = CELL_LIMIT) -> str:
    """Foreign text safe inside a markdown table cell: one line, clean, no bidirectional control (see
    :func:`gear_harness.text.one_line`), with no pipe, HTML, link, image or live scheme, and each bare URL a
    code span (see :func:`_inert`); cut at ``limit`` characters of the text (None: never) with "…". ``""``
    for None or NaN."""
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
