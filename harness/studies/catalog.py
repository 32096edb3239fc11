"""The studies ``gear-harness reproduce`` knows, by name: :func:`studies` and :func:`get_study`.

The catalog sits above the studies it lists (each a :class:`gear_harness.studies.reproduce.Study`, defined
by its own module) and above the machinery that runs them (:mod:`gear_harness.studies.reproduce`), so that
neither imports the other's. A new study is one line in :func:`studies`.
"""

from __future__ import annotations

from .reproduce import Study


def studies() -> dict[str, Study]:
    """The studies ``reproduce`` knows, by name."""
    from .paper import WANG_WEN_2006

    return {WANG_WEN_2006.name: WANG_WEN_2006}


def get_study(name: str) -> Study:
    """The study called ``name``; ``ValueError`` naming the known ones otherwise."""
    known = studies()
    if name not in known:
        raise ValueError(f"study={name!r} is not known; allowed: {', '.join(sorted(known))}")
    return known[name]
