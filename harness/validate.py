"""Checks of user input, with messages that name the bad value and what is allowed.

Numbers typed by a user (command-line options, problem parameters given as text) are read by
:func:`parse_float`, :func:`parse_int` and :func:`parse_complex`, which accept ASCII literals only:
Python's ``float()`` and ``int()`` also take ``1_0e-5``, Arabic-Indic digits (``١e-4``), fullwidth ones
(``１``), ``nan``, ``inf`` and surrounding Unicode whitespace, none of which a user means as a number
here. Each raises ``ValueError`` with a message that says what is allowed.

:func:`bounded` makes the ``check`` of a :class:`gear_harness.core.Parameter` for a range of values.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

#: an ASCII decimal literal: optional sign, digits with an optional point, optional exponent
_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
#: the characters of Python's complex literals ("-1.5+2e3j", "(1-2j)", "3j"), letters other than e and j excluded
_COMPLEX_CHARACTERS = re.compile(r"[0-9.eEjJ+\-()]+", re.ASCII)
#: what surrounds a number and is dropped: ASCII spaces and tabs only
_BLANKS = " \t"
_NON_FINITE = {"nan", "inf", "infinity"}

FLOAT_SYNTAX = "an ASCII decimal number such as 0.5, -2 or 1e-6"
INT_SYNTAX = "an ASCII integer such as 3 or -2"
COMPLEX_SYNTAX = "an ASCII number as Python writes it, such as -1, 2.5e3 or -1+10j"

#: the smallest rtol accepted: SciPy raises smaller ones to 100 ε ≈ 2.2e-14 and other codes fail below it
MIN_RTOL = 1e-14


def _says_non_finite(text: str) -> bool:
    return text.strip().lstrip("+-").lower() in _NON_FINITE


def parse_float(text: str, *, finite: bool = True) -> float:
    """``text`` as a float when it is an ASCII decimal literal (surrounding spaces and tabs dropped);
    ``ValueError`` with what is allowed otherwise, and for a literal that overflows to infinity or underflows
    to zero. (``finite=False`` lets ``nan``, ``inf`` and ``-inf`` through.)"""
    if not isinstance(text, str):
        raise ValueError(f"is not text; allowed: {FLOAT_SYNTAX}")
    stripped = text.strip(_BLANKS)
    if not finite and stripped.lstrip("+-").lower() in _NON_FINITE:
        return float(stripped)
    if _says_non_finite(text):
        raise ValueError(f"is not a finite number; allowed: {FLOAT_SYNTAX}")
    if not _DECIMAL.fullmatch(stripped):
        raise ValueError(f"is not a number; allowed: {FLOAT_SYNTAX} (no underscores, other digits or spaces)")
    value = float(stripped)
    if not math.isfinite(value):
        raise ValueError(f"is too large for a double (it overflows to {value}); allowed: {FLOAT_SYNTAX} "
                         "with a magnitude below 1.8e308")
    mantissa = re.split("[eE]", stripped)[0]
    if value == 0.0 and mantissa.strip("+-.0"):
        raise ValueError("is too small for a double (it underflows to 0); allowed: 0 or a magnitude above 5e-324")
    return value


def parse_int(text: str) -> int:
    """``text`` as an int when it is an ASCII integer literal; ``ValueError`` with what is allowed otherwise."""
    if not isinstance(text, str):
        raise ValueError(f"is not text; allowed: {INT_SYNTAX}")
    stripped = text.strip(_BLANKS)
    if not _INTEGER.fullmatch(stripped):
        raise ValueError(f"is not an integer; allowed: {INT_SYNTAX} (no underscores, other digits, points or "
                         "exponents)")
    try:
        return int(stripped)
    except ValueError:  # more digits than Python converts (sys.get_int_max_str_digits())
        raise ValueError(f"has too many digits; allowed: {INT_SYNTAX}") from None


def parse_complex(text: str) -> complex:
    """``text`` as a finite complex number when it is Python's ASCII complex literal ("-1+10j", "3j",
    "(2-1e3j)", "-4"); ``ValueError`` with what is allowed otherwise."""
    if not isinstance(text, str):
        raise ValueError(f"is not text; allowed: {COMPLEX_SYNTAX}")
    stripped = text.strip(_BLANKS)
    if not _COMPLEX_CHARACTERS.fullmatch(stripped):
        if re.search("nan|inf", stripped, re.IGNORECASE):
            raise ValueError(f"is not a finite number; allowed: {COMPLEX_SYNTAX}")
        raise ValueError(f"is not a number; allowed: {COMPLEX_SYNTAX} (no underscores, other digits or spaces)")
    try:
        value = complex(stripped)
    except ValueError:
        raise ValueError(f"is not a number; allowed: {COMPLEX_SYNTAX}") from None
    if not (math.isfinite(value.real) and math.isfinite(value.imag)):
        raise ValueError(f"is too large for a double (it overflows to {value}); allowed: {COMPLEX_SYNTAX}")
    return value


def number_text(value: float) -> str:
    """A short text of a bound: ``1e-06``-free (``1e-6``), integers without a point."""
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    if float(value).is_integer() and abs(value) < 1e6:
        return str(int(value))
    text = f"{value:.6g}"
    mantissa, e, exponent = text.partition("e")
    return mantissa + (f"e{int(exponent)}" if e else "")


def range_text(name: str, low: float | None, high: float | None, *, low_open: bool = False,
               high_open: bool = False, labels: tuple[str | None, str | None] = (None, None)) -> str:
    """``"0.01 ≤ Omega ≤ 100"``, ``"lam < 0"``, ``"N ≥ 5"``; ``labels`` replace the numbers' texts
    (``"2π"``, for a bound that no short decimal text gives exactly)."""
    parts = []
    if low is not None:
        parts.append(f"{labels[0] or number_text(low)} {'<' if low_open else '≤'} ")
    parts.append(name)
    if high is not None:
        parts.append(f" {'<' if high_open else '≤'} {labels[1] or number_text(high)}")
    return "".join(parts)


def bounded(name: str, low: float | None = None, high: float | None = None, *, low_open: bool = False,
            high_open: bool = False, why: str = "",
            labels: tuple[str | None, str | None] = (None, None)) -> Callable[[Any], str | None]:
    """The ``check`` of a parameter ``name`` whose values must lie between ``low`` and ``high`` (``None``:
    unbounded; ``*_open``: the bound itself is excluded). The message says what is wrong and gives the
    range ("must be > 0; allowed: 0.01 ≤ Omega ≤ 100"), followed by ``why`` in parentheses. ``labels``: the
    bounds' texts in the message, when not their numbers (see :func:`range_text`)."""
    allowed = range_text(name, low, high, low_open=low_open, high_open=high_open, labels=labels)
    note = f" ({why})" if why else ""

    def check(value: Any) -> str | None:
        try:
            number = float(value)
        except (TypeError, ValueError):
            return f"is not a number; allowed: {allowed}{note}"
        above = low is None or (number > low if low_open else number >= low)
        below = high is None or (number < high if high_open else number <= high)
        if above and below and math.isfinite(number):
            return None
        if not above and low is not None and low >= 0 and number <= 0:
            what = "must be > 0" if (low > 0 or low_open) else "must be ≥ 0"
        elif not below and high is not None and high <= 0 and number >= 0:
            what = "must be < 0" if (high < 0 or high_open) else "must be ≤ 0"
        else:
            what = "is too small" if not above else "is too large"
        return f"{what}; allowed: {allowed}{note}"

    return check


def _number(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def check_rtol(rtol: float) -> None:
    """Raise ``ValueError`` for an rtol outside [:data:`MIN_RTOL`, 1) or NaN: the rule of every command that takes
    one (``run``, ``sweep``, :class:`gear_harness.studies.sweep_spec.SweepSpec`)."""
    r = _number(rtol)
    if not (MIN_RTOL <= r < 1.0):
        raise ValueError(f"rtol={rtol!r} is not allowed: rtol must be a number with {number_text(MIN_RTOL)} ≤ "
                         "rtol < 1 (below it a double-precision solve cannot meet the tolerance)")


def check_step(h: float) -> None:
    """Raise ``ValueError`` for a fixed step h ≤ 0 or non-finite."""
    s = _number(h)
    if not (s > 0.0 and math.isfinite(s)):
        raise ValueError(f"h={h!r} is not allowed: the step h must be a finite number > 0")


def check_atol(atol: float | None) -> None:
    """Raise ``ValueError`` for an atol that is not one finite number ≥ 0 (``None``: the problem's own)."""
    if atol is None:
        return
    if np.ndim(atol) != 0:
        raise ValueError(f"atol={atol!r} is not allowed: give one number (per-component absolute tolerances "
                         "come from the problem's atol_for)")
    a = _number(atol)
    if not (a >= 0.0 and math.isfinite(a)):
        raise ValueError(f"atol={atol!r} is not allowed: atol must be a finite number ≥ 0")


def check_settings(rtols: Iterable[float], steps: Iterable[float], atol: float | None, repeats: int) -> None:
    """Raise ``ValueError`` for an rtol outside [1e-14, 1) or NaN (:func:`check_rtol`); an h ≤ 0 or non-finite
    (:func:`check_step`); an atol < 0 or non-finite (:func:`check_atol`); repeats < 1."""
    for rtol in rtols:
        check_rtol(rtol)
    for h in steps:
        check_step(h)
    check_atol(atol)
    if not (isinstance(repeats, int) and not isinstance(repeats, bool) and repeats >= 1):
        raise ValueError(f"repeats={repeats!r} is not allowed: repeats must be an integer ≥ 1")
