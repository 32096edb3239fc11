"""How each method looks and where it is drawn: one colour and marker per method in every figure of the
project (:func:`method_style`), the family a crowded work-precision diagram is split by (:func:`method_family`,
:func:`diagram_groups`: one diagram per family when more than :data:`MAX_METHODS_PER_DIAGRAM` methods share a
problem) and a diagram's file name (:func:`figure_name`, ``wp-<problem>[-<parameters>][-<family>].png``).
:mod:`gear_harness.figures` draws with these; only :func:`method_family` reads the registry."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable, Collection, Iterable

from .text import one_line

#: fixed styles of the built-in methods: one per method, the same in every figure. Every marker differs from
#: the others of the method's family (:func:`method_family`: the methods a split diagram shows together) and of
#: its origin (ours ``gear*``, ``cvode-*``, ``scipy-*``); the colours were chosen (a search over muted hues, a few
#: kept: gear red, CVODE's BDF blue, SciPy's BDF green, euler grey, rk4 black) so that any two are at least 19
#: apart in CIELAB (ΔE76) and any two of one family at least 38 (tests/test_figures.py checks 15 and 30). No light
#: colour: a point's label is written in its colour. "x" is not here: it marks the cells that are not ok.
BUILTIN_STYLES = {
    # implicit (adaptive, solving nonlinear systems)
    "gear": ("#d62728", "o"),
    "gear-python": ("#70102d", "H"),
    "cvode-bdf": ("#1f77b4", "s"),
    "cvode-bdf-spgmr": ("#cd1daa", "D"),
    "cvode-bdf-spgmr-lu": ("#5c1070", "P"),
    "scipy-bdf": ("#2ca02c", "^"),
    "scipy-lsoda": ("#9f9328", "p"),
    "scipy-radau": ("#19665e", "h"),
    # SUNDIALS 7.9 through scikit-sundae (all four implicit: its Adams iterates by Newton)
    "sundae-cvode-bdf": ("#aa69bf", "v"),
    "sundae-cvode-adams": ("#bf6986", "<"),
    "sundae-cvode-bdf-band": ("#a67a5b", ">"),
    "sundae-cvode-bdf-sparse": ("#6913bf", "8"),
    # explicit (adaptive)
    "gear-adams": ("#bc592f", "^"),
    "gear-adams-python": ("#289f9f", "v"),
    "cvode-adams": ("#289f58", "o"),
    "heyoka": ("#5c5123", "*"),
    "scipy-rk45": ("#832165", "<"),
    "scipy-dop853": ("#1d41cd", "D"),
    # the paper's rows (Table 1, both readings)
    "gear-k": ("#9f19ae", "s"),
    "instantaneous-linear": ("#6f9f28", "<"),
    "taylor": ("#28409f", "h"),
    "taylor-2": ("#235c29", "d"),
    "state-space": ("#bc2f4b", ">"),
    "state-space-etd2": ("#2d5276", "8"),
    # the other fixed-step methods
    "adams": ("#19ae90", "D"),
    "euler": ("#7f7f7f", "v"),
    "rk4": ("#252525", "p"),
    "gear-k1": ("#237010", "<"),
    "gear-k2": ("#45235c", ">"),
    "gear-k3": ("#2d148f", "8"),
    "gear-k5": ("#8f1414", "h"),
    "gear-k6": ("#cd1d75", "d"),
}
#: colours and markers a method without a fixed style draws from, by a hash of its name (no colour of
#: :data:`BUILTIN_STYLES`: a plugin never looks exactly like a built-in method)
HASHED_COLORS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#b15928", "#31a354",
                 "#756bb1", "#636363", "#ad494a", "#a55194")
HASHED_MARKERS = ("o", "s", "^", "v", "D", "<", ">", "p", "h", "*", "d", "8")


def method_style(name: str) -> dict[str, str]:
    """The colour and marker of method ``name``: ``{"color": "#rrggbb", "marker": <matplotlib marker>}``.

    The same name always gets the same style, whatever else a figure shows, in every process: a built-in
    method its entry in :data:`BUILTIN_STYLES` (every registered built-in has one, all distinct), any other
    name (a plugin's, a derived ``<name>+restart``) a colour and a marker picked by a SHA-256 of the name (not
    Python's salted ``hash``) from :data:`HASHED_COLORS` and :data:`HASHED_MARKERS`: never a built-in's
    colour, but it may coincide with another such name's."""
    if name in BUILTIN_STYLES:
        color, marker = BUILTIN_STYLES[name]
    else:
        digest = hashlib.sha256(str(name).encode("utf-8", "surrogatepass")).digest()
        color = HASHED_COLORS[digest[0] % len(HASHED_COLORS)]
        marker = HASHED_MARKERS[digest[1] % len(HASHED_MARKERS)]
    return {"color": color, "marker": marker}


#: the families a crowded diagram is split by (:func:`method_family`), in the order their diagrams come, each
#: with the words a title names it by. File-name safe: they end the figures' names (``wp-<problem>-<family>.png``)
FAMILIES = {
    "paper-rows": "the paper's Table 1 methods",
    "implicit": "adaptive implicit methods",
    "explicit": "adaptive explicit methods",
    "fixed-step": "other fixed-step methods",
    "other": "methods of unknown traits",
}
#: the methods of the paper's Table 1 rows, at both readings: the methods of
#: :data:`gear_harness.studies.comparison.READINGS` (not imported: that module imports this one; a test checks
#: that the two agree)
PAPER_ROW_METHODS = frozenset({"instantaneous-linear", "taylor", "taylor-2", "state-space", "state-space-etd2",
                               "gear-k"})
#: a diagram with more methods than this is split into one diagram per family (see :func:`diagram_groups`)
MAX_METHODS_PER_DIAGRAM = 8


def family_of(name: str, capabilities: object | None) -> str:
    """The family of method ``name`` with ``capabilities`` (a :class:`~gear_harness.core.Capabilities`, or
    None when not known), a key of :data:`FAMILIES`, by the first rule that holds:

    1. ``"paper-rows"``: ``name`` is one of :data:`PAPER_ROW_METHODS` (the paper's Table 1);
    2. ``"implicit"``: ``adaptive`` and ``implicit`` (an adaptive method with both traits counts as adaptive);
    3. ``"explicit"``: ``adaptive`` and not ``implicit``;
    4. ``"fixed-step"``: ``fixed_step`` (implicit or not);
    5. ``"other"``: no capabilities, or neither trait."""
    if name in PAPER_ROW_METHODS:
        return "paper-rows"
    adaptive = bool(getattr(capabilities, "adaptive", False))
    if adaptive:
        return "implicit" if getattr(capabilities, "implicit", False) else "explicit"
    if getattr(capabilities, "fixed_step", False):
        return "fixed-step"
    return "other"


def method_family(name: str) -> str:
    """The family of the method registered as ``name`` (or a derived name such as ``<name>+restart``):
    :func:`family_of` its registered capabilities. A name the registry does not know, a plugin that is
    unavailable and a method whose ``capabilities`` raises have no known traits: ``"other"`` (but a paper's row
    is ``"paper-rows"`` by its name). Reads the registry (loading the plugins' entry points); never raises."""
    from .registry import get_method

    try:
        capabilities = get_method(name).capabilities
    except Exception:  # noqa: BLE001 - unknown, unavailable or a plugin's hook that raises: no known traits
        capabilities = None
    return family_of(name, capabilities)


def diagram_groups(methods: Iterable[str], family: Callable[[str], str] = method_family,
                   limit: int = MAX_METHODS_PER_DIAGRAM) -> dict[str | None, list[str]]:
    """How one problem's ``methods`` are drawn: ``{None: all of them}`` (one diagram) when there are at most
    ``limit``, else one diagram per family present, ``{family: its methods}`` in the order of
    :data:`FAMILIES` (an unknown family's name last); methods sorted, duplicates once. A family larger than
    ``limit`` is still one diagram: the split is by family, never within one."""
    names = sorted({str(m) for m in methods})
    if len(names) <= limit:
        return {None: names} if names else {}
    groups: dict[str, list[str]] = {}
    for name in names:
        groups.setdefault(family(name), []).append(name)
    order = list(FAMILIES)
    return {f: groups[f] for f in sorted(groups, key=lambda f: (order.index(f) if f in order else len(order), f))}


#: the longest file name of a figure (:func:`figure_name`), ".png" included
FIGURE_NAME_LIMIT = 80
#: the length of the hash suffix that tells two figures apart whose names would otherwise be the same
NAME_HASH_LENGTH = 8


def name_part(text: object) -> str:
    """``text`` as a part of a file name: lower case, each run of characters other than ``a-z`` and ``0-9``
    one ``-``, none at either end (``"Omega=0.8, zeta=0.05"`` -> ``"omega-0-8-zeta-0-05"``)."""
    return re.sub(r"[^a-z0-9]+", "-", one_line(text).lower()).strip("-")


def figure_name(problem: str, params: str = "", family: str | None = None, taken: Collection[str] = (),
                key: str = "") -> str:
    """The file name of a work-precision diagram: ``wp-<problem>[-<params>][-<family>].png``, each part
    sanitised by :func:`name_part` (so the name is ``[a-z0-9-]`` and ``.png``): ``problem`` the problem's name,
    ``params`` what tells its parameter set from the problem's others (``"backlash=exact"``; ``""`` when it has
    one), ``family`` the family of the methods shown (None: all of them), e.g.
    ``wp-gear-pair-backlash-exact-implicit.png``.

    At most :data:`FIGURE_NAME_LIMIT` characters: the parameters' part is cut first, then the problem's (the
    family's never). Unique among ``taken`` (the names already used in the report): only when the name is
    taken (two parameter sets that differ past the cut, or in case only) is a short hash added,
    ``-<8 hex digits>`` of SHA-256 of ``problem``, ``key`` (what identifies the set: its parameters' JSON) and
    ``family``, and, should that be taken too, ``-2``, ``-3`` … after it."""
    tail = f"-{name_part(family)}" if family and name_part(family) else ""

    def name(suffix: str = "") -> str:
        room = FIGURE_NAME_LIMIT - len("wp-.png") - len(tail) - len(suffix)
        head = name_part(problem) or "figure"
        extra = name_part(params)
        if extra and len(head) + 1 + len(extra) > room:
            extra = extra[: max(room - len(head) - 1, 0)].rstrip("-")
        head = (f"{head}-{extra}" if extra else head)[: max(room, 1)].rstrip("-")
        return f"wp-{head}{tail}{suffix}.png"

    plain_name = name()
    if plain_name not in taken:
        return plain_name
    digest = hashlib.sha256("\0".join((str(problem), str(key), str(family or ""))).encode("utf-8", "surrogatepass"))
    suffix = "-" + digest.hexdigest()[:NAME_HASH_LENGTH]
    candidate, count = name(suffix), 1
    while candidate in taken:
        count += 1
        candidate = name(f"{suffix}-{count}")
    return candidate
