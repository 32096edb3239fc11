"""``gear-harness list methods|problems``: the registry's methods and problems as a table or blocks wrapped to
the terminal, and the short texts of numbers and descriptions the other commands print too."""

from __future__ import annotations

import argparse
import re
import shutil
from collections.abc import Sequence

import numpy as np

from .. import registry
from ..options import BuildFailure, build_problem, default_memory_limit
from ..registry import Unavailable
from .checks import one_line

#: seconds a problem's factory may take to build for ``list problems`` (a plugin's is built in a sandboxed child
#: first, :func:`gear_harness.options.build_problem`): past it, the problem is listed as unavailable
LIST_BUILD_LIMIT = 10.0
#: the narrowest a listing is made, whatever the terminal says
MIN_LIST_WIDTH = 60
#: the widest a wrapped middle column of a listing may be
MAX_COLUMN_WIDTH = 24


def list_command(args: argparse.Namespace) -> int:
    """``gear-harness list``: the methods (status, capabilities, description) or the problems (size, tags,
    suggested atol, parameters with defaults, summary and citation). A plugin's hook or factory that fails (raises
    anything, hangs past :data:`LIST_BUILD_LIMIT`, crashes) lists its entry as unavailable with the reason.
    Without ``what``, both: the methods, then the problems."""
    if args.what is None:
        for what in ("methods", "problems"):
            print(f"{what}:", flush=True)
            list_command(argparse.Namespace(**{**vars(args), "what": what}))
            print(flush=True)
        return 0
    if args.what == "methods":
        rows = []
        for name, method in sorted(registry.methods().items()):
            if isinstance(method, Unavailable):
                rows.append((name, "unavailable", "", method.reason))
                continue
            try:  # the plugin's hooks, in this process: one that raises is listed as unavailable with its error
                reason = method.availability()
                traits = ", ".join(f"{k}={v}" if not isinstance(v, bool) else k
                                   for k, v in method.capabilities.as_dict().items() if v)
                description = str(method.description)
            except Exception as exc:  # noqa: BLE001
                rows.append((name, "unavailable", "", f"its hooks raised {type(exc).__name__}: {exc}"))
                continue
            rows.append((name, "unavailable" if reason else "available", traits, str(reason or description)))
        _print_table(("method", "status", "capabilities", "description"), rows)
    else:
        blocks = []
        for name, factory in sorted(registry.problems().items()):
            if isinstance(factory, Unavailable):
                blocks.append((f"{name}: unavailable", [factory.reason]))
                continue
            problem = build_problem(name, time_limit=LIST_BUILD_LIMIT, memory_limit=default_memory_limit(1) or 0)
            if isinstance(problem, BuildFailure):  # a broken plugin is listed with its error
                blocks.append((f"{name}: unavailable", [problem.message]))
                continue
            try:
                params = ", ".join(f"{p.name}={p.default:.6g}" if isinstance(p.default, float)
                                   else f"{p.name}={p.default}" for p in factory.parameters)
                blocks.append((f"{name} (n={problem.n}; {', '.join(sorted(problem.tags))})",
                               [f"suggested atol: {_atol_rule(problem)}", f"parameters (defaults): {params or 'none'}",
                                f"{shorten(str(factory.summary or problem.description), 200)} "
                                f"[{shorten(str(problem.citation), 120)}]"]))
            except Exception as exc:  # noqa: BLE001 - a broken plugin is listed with its error
                blocks.append((f"{name}: unavailable", [f"{type(exc).__name__}: {exc}"]))
        _print_blocks(blocks)
    return 0


def _print_blocks(blocks: Sequence[tuple[str, Sequence[str]]]) -> None:
    """Each ``(heading, lines)`` as the heading, then its lines indented, every line wrapped to the terminal
    (``COLUMNS``, else 100; at least :data:`MIN_LIST_WIDTH`)."""
    import textwrap

    width = max(shutil.get_terminal_size((100, 24)).columns, MIN_LIST_WIDTH)
    for heading, lines in blocks:
        print(textwrap.fill(one_line(heading), width=width, subsequent_indent="    "))
        for line in lines:
            print(textwrap.fill(one_line(line), width=width, initial_indent="    ", subsequent_indent="      "))


def _atol_rule(problem) -> str:
    """The problem's suggested atol as a rule of rtol: its ``atol_rule`` text when it has one; else, when
    ``suggested_atol`` is proportional to rtol (the same at rtol 1e-4 and 1e-8), ``"k·rtol"`` (a range of k
    when it differs per component); else its value at rtol=1e-6."""
    rule = getattr(problem, "atol_rule", None)
    if isinstance(rule, str) and rule.strip():
        return shorten(rule, 60)
    try:
        loose, tight, middle = (np.asarray(problem.suggested_atol(r), dtype=float).ravel() for r in (1e-4, 1e-8, 1e-6))
    except Exception as exc:  # noqa: BLE001 - a broken plugin is listed with its error
        return f"unknown ({type(exc).__name__})"
    if loose.shape == tight.shape and np.allclose(loose / 1e-4, tight / 1e-8, rtol=1e-9, atol=0):
        k = loose / 1e-4
        if np.all(k == k[0]):
            return "atol = rtol" if k[0] == 1 else f"atol = {exp_text(k[0])}·rtol"
        return f"atol = ({exp_text(k.min())}…{exp_text(k.max())})·rtol per component"
    if np.all(middle == middle[0]):
        return f"atol(1e-6) = {exp_text(middle[0])}"
    return f"atol(1e-6) = {exp_text(middle.min())}…{exp_text(middle.max())} per component"


def exp_text(value: float) -> str:
    """``value`` to 3 significant digits, an exponent without leading zeros (``1e-6``, not ``1e-06``)."""
    return re.sub(r"e([+-])0+(\d)", r"e\1\2", f"{value:.3g}")


def shorten(text: str, limit: int) -> str:
    """``text`` cut to at most ``limit`` characters, at a word boundary, with an ellipsis."""
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1].rsplit(" ", 1)[0] + " …"


def _print_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    """``rows`` as a plain table no wider than the terminal (``COLUMNS``, else 100; at least
    :data:`MIN_LIST_WIDTH`): the first two columns as they are, the middle ones wrapped at
    :data:`MAX_COLUMN_WIDTH`, the last (the description) wrapped in what is left."""
    from tabulate import tabulate

    width = max(shutil.get_terminal_size((100, 24)).columns, MIN_LIST_WIDTH)
    natural = [max([len(str(h))] + [len(str(r[i])) for r in rows]) for i, h in enumerate(header)]
    middle = [min(w, MAX_COLUMN_WIDTH) for w in natural[2:-1]]
    last = max(width - natural[0] - natural[1] - sum(middle) - 2 * (len(header) - 1), 12)
    while True:
        text = tabulate(rows, headers=header, tablefmt="simple", maxcolwidths=[None, None, *middle, last])
        widest = max(len(line) for line in text.splitlines())
        if widest <= width or last <= 12:
            break
        last = max(last - (widest - width), 12)
    print(text)
