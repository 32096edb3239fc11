"""The method and problem registries.

Built-in methods and problems are registered exactly as a third-party plugin is: through entry points
of the groups ``gear_harness.methods`` and ``gear_harness.problems`` (see ``pyproject.toml``). An entry
point names a :class:`~gear_harness.core.Method` instance, or a :class:`~gear_harness.core.Problem` /
:class:`~gear_harness.core.ProblemFactory`. Inside a script or notebook, :func:`register_method` and
:func:`register_problem` do the same at run time.

A method may also answer to other names: those in its ``aliases`` attribute (a tuple of names; none
when it has no such attribute). :func:`get_method` resolves an alias to the method itself, and
:func:`methods` lists the method once, under its name, so that a run over every method has one row per
method. A registered name always wins over an alias of the same spelling.

Derived names (:class:`Variant`, :func:`register_variant`): ``"<name><suffix>"`` names the method ``name`` in
another form, made on first use and not listed; the package registers ``"+restart"``
(:mod:`gear_harness.switching`).

Entry points are loaded lazily, on first use. A plugin that fails to import is kept as an
:class:`Unavailable` entry with its error, so that listing the others still works and runs show it as
a row with status ``unavailable``: an exception, and also a ``SystemExit`` or a ``KeyboardInterrupt`` its
module raises (``"its import raised SystemExit(0)"``, with what it printed meanwhile; a real interrupt of the
user, a SIGINT during the import, still stops the command), and a method whose ``capabilities`` raises when
it is read (``"its capabilities raised …"``).
"""

from __future__ import annotations

import difflib
import os
import re
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from types import MappingProxyType
from typing import Any

from .core import Capabilities, Method, Problem, ProblemFactory

#: what a method or problem name may be: it becomes part of cache and figure file names
NAME_PATTERN = re.compile(r"\A[A-Za-z0-9][A-Za-z0-9._-]{0,79}\Z")
METHOD_GROUP = "gear_harness.methods"
PROBLEM_GROUP = "gear_harness.problems"


#: the environment variable that chooses between distributions registering the same name:
#: ``name=distribution`` pairs, comma-separated (``GEAR_HARNESS_PREFER="rk4=gear-harness"``)
PREFER_ENV = "GEAR_HARNESS_PREFER"


def preferences() -> dict[str, str]:
    """``name -> distribution`` from :data:`PREFER_ENV` (distribution names compared normalized)."""
    out: dict[str, str] = {}
    for item in os.environ.get(PREFER_ENV, "").split(","):
        name, eq, dist = item.partition("=")
        if eq and name.strip() and dist.strip():
            out[name.strip()] = _normalized(dist)
    return out


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name.strip()).lower()


def _distribution_name(ep: Any) -> str | None:
    try:
        return _normalized(ep.dist.metadata["Name"]) if ep.dist is not None else None
    except Exception:  # noqa: BLE001
        return None


def _clash(kind: str, name: str, eps: list) -> str:
    """Why a name registered by several distributions is unavailable, and how to choose one."""
    def label(ep: Any) -> str:
        try:
            return f"{ep.dist.metadata['Name']} {ep.dist.version} ({ep.value})"
        except Exception:  # noqa: BLE001
            return f"an unknown distribution ({ep.value})"

    return (f"the {kind} name {name!r} is registered by {len(eps)} distributions: "
            f"{'; '.join(label(ep) for ep in eps)}; none is used until you choose one with "
            f"{PREFER_ENV}={name}=<distribution>")


class ImportRaised(Exception):
    """A plugin's module raised a ``BaseException`` that is not an ``Exception`` (``SystemExit``, a
    ``KeyboardInterrupt`` of its own, …) while it was imported; the message says which, and what it printed."""


#: how much of what a failing plugin printed while it was imported its reason quotes
PRINTED_CHARS = 300


def _import_entry_point(ep: Any) -> Any:
    """``ep.load()``, with what the plugin prints meanwhile held back: quoted in the reason of a bad import,
    printed on stderr after a good one. A ``BaseException`` that is not an ``Exception`` becomes
    :class:`ImportRaised` (``"its import raised SystemExit(0)"``), except a ``KeyboardInterrupt`` from a real
    interrupt (a SIGINT that came during the import, when this is the main thread): that one stops the command, as
    any interrupt does."""
    import contextlib
    import io
    import signal
    import sys

    printed = io.StringIO()
    interrupted: list[bool] = []
    previous: dict[int, Any] = {}
    main = threading.current_thread() is threading.main_thread()
    if main:
        def on_interrupt(signum: int, frame: Any) -> None:
            interrupted.append(True)
            raise KeyboardInterrupt

        def on_terminate(signum: int, frame: Any) -> None:
            """A SIGTERM during the import: recorded, then handled as the command handles it."""
            interrupted.append(True)
            handler = previous.get(signal.SIGTERM)
            if callable(handler):
                handler(signum, frame)
            elif handler != signal.SIG_IGN:
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                os.kill(os.getpid(), signal.SIGTERM)

        try:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, on_interrupt)
            previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, on_terminate)
        except (ValueError, OSError):
            main = False
    ok = False
    try:
        with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
            obj = ep.load()
        ok = True
        return obj
    except Exception:
        raise
    except KeyboardInterrupt:
        if interrupted or not main:  # the user's interrupt (or one that cannot be told from it): stop
            raise
        raise ImportRaised(_raised_text(KeyboardInterrupt(), printed.getvalue())) from None
    except BaseException as exc:  # noqa: BLE001 - SystemExit & co. of a plugin cost its entries only
        if interrupted:  # what the command's own signal handler raised: it stops the command
            raise
        raise ImportRaised(_raised_text(exc, printed.getvalue())) from None
    finally:
        for signum, handler in previous.items():
            try:
                signal.signal(signum, handler if handler is not None else
                              signal.default_int_handler if signum == signal.SIGINT else signal.SIG_DFL)
            except (ValueError, OSError, TypeError):
                pass
        if ok and printed.getvalue():
            try:
                sys.stderr.write(printed.getvalue())
            except (OSError, ValueError):
                pass


def _raised_text(exc: BaseException, printed: str) -> str:
    """``"its import raised SystemExit(2) (it printed: 'usage: …')"``."""
    args = ", ".join(repr(arg) for arg in exc.args)
    text = f"its import raised {type(exc).__name__}({args})"
    printed = " ".join(printed.split())
    if printed:
        quoted = printed if len(printed) <= PRINTED_CHARS else "…" + printed[-(PRINTED_CHARS - 1):]
        text += f" (it printed: {quoted!r})"
    return text


class HookRaised(Exception):
    """A method's hook read when it is registered (its ``capabilities``) raised; the message says what."""

    def __str__(self) -> str:
        return str(self.args[0])


class UnknownNameError(KeyError):
    """An unknown method or problem name; the message suggests the closest registered names."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


@dataclass(frozen=True)
class Unavailable:
    """A registered name whose plugin could not be loaded, with the reason (and an install hint)."""

    name: str
    reason: str
    origin: str


@dataclass
class _Registry:
    kind: str
    group: str
    entries: dict[str, Any]
    loaded: bool = False

    def __post_init__(self) -> None:
        self.lock = threading.RLock()
        #: name -> (the entry loaded from an entry point, "distribution version" of the package that has it)
        self.distributions: dict[str, tuple[Any, str]] = {}

    def load_entry_points(self) -> None:
        with self.lock:
            if self.loaded:
                return
            self.loaded = True
            found: dict[str, list] = {}
            for ep in entry_points(group=self.group):
                found.setdefault(ep.name, []).append(ep)
            preferred = preferences()
            for name, eps in found.items():
                if name in self.entries:
                    continue  # a runtime registration wins over an entry point of the same name
                if len(eps) > 1:
                    chosen = [ep for ep in eps if _distribution_name(ep) == preferred.get(name)]
                    if len(chosen) != 1:
                        self.entries[name] = Unavailable(name, _clash(self.kind, name, eps), eps[0].value)
                        continue
                    eps = chosen
                self._load(name, eps[0])

    def _load(self, name: str, ep: Any) -> None:
        try:
            obj = _import_entry_point(ep)
            self.entries[name] = self.check(name, obj, f"entry point {ep.value}")
        except (ImportRaised, HookRaised) as exc:  # SystemExit … raised by the plugin's module; a hook that raised
            self.entries[name] = Unavailable(name, str(exc), ep.value)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the others
            hint = getattr(exc, "install_hint", "")
            reason = f"{type(exc).__name__}: {exc}" + (f" ({hint})" if hint else "")
            self.entries[name] = Unavailable(name, reason, ep.value)
        try:
            dist = ep.dist
            if dist is not None:
                self.distributions[name] = (self.entries[name], f"{dist.metadata['Name']} {dist.version}")
                _DISTRIBUTION_NAMES[(self.kind, name)] = _normalized(dist.metadata["Name"])
        except Exception:  # noqa: BLE001 - unreadable metadata costs the provenance, not the plugin
            pass

    def check(self, name: str, obj: Any, origin: str) -> Any:
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise ValueError(
                f"{origin}: a {self.kind} name must be 1-80 letters, digits, '.', '_' or '-', starting with a "
                f"letter or digit (it becomes part of file names); got {name!r}"
            )
        if self.kind == "method":
            if not isinstance(obj, Method):
                raise TypeError(f"{origin} is a {type(obj).__name__}, not a gear_harness.Method instance")
            if obj.name != name:
                raise ValueError(f"{origin} registers the name {name!r} for a method named {obj.name!r}")
            try:  # read by the runner and the listing in this process: a hook that raises makes it unusable
                capabilities = obj.capabilities
            except Exception as exc:  # noqa: BLE001
                raise HookRaised(f"its capabilities raised {type(exc).__name__}: {exc}") from None
            if not isinstance(capabilities, Capabilities):
                raise TypeError(f"{origin}: the capabilities of method {name!r} must be a gear_harness.Capabilities, "
                                f"got a {type(capabilities).__name__}")
            aliases = getattr(obj, "aliases", ())
            if not isinstance(aliases, tuple):
                raise TypeError(f"{origin}: the aliases of method {name!r} must be a tuple of names, got {aliases!r}")
            for alias in aliases:
                if not isinstance(alias, str) or not NAME_PATTERN.match(alias) or alias == name:
                    raise ValueError(f"{origin}: method {name!r} has the alias {alias!r}; an alias must be a name "
                                     f"other than the method's own, of 1-80 letters, digits, '.', '_' or '-', starting "
                                     f"with a letter or digit")
            return obj
        if isinstance(obj, Problem):
            obj = ProblemFactory.of(obj)
        if not isinstance(obj, ProblemFactory):
            raise TypeError(f"{origin} is a {type(obj).__name__}, not a harness Problem or ProblemFactory")
        if obj.name != name:
            raise ValueError(f"{origin} registers the name {name!r} for a problem named {obj.name!r}")
        return obj

    def register(self, obj: Any, replace: bool) -> None:
        self.load_entry_points()
        expected = Method if self.kind == "method" else (Problem, ProblemFactory)
        if not isinstance(obj, expected):
            raise TypeError(f"register_{self.kind} got a {type(obj).__name__}, not a gear_harness.{self.kind.title()}")
        name = getattr(obj, "name", None)
        obj = self.check(name, obj, f"register_{self.kind}({name!r})")
        with self.lock:
            if name in self.entries and not replace:
                raise ValueError(f"a {self.kind} named {name!r} is registered already; pass replace=True to replace it")
            self.entries[name] = obj

    def get(self, name: str) -> Any:
        self.load_entry_points()
        with self.lock:
            if name in self.entries:
                return self.entries[name]
            owners = [entry for entry in self.entries.values() if name in getattr(entry, "aliases", ())]
            if len(owners) == 1:
                return owners[0]
            if owners:
                raise UnknownNameError(f"the {self.kind} name {name!r} is an alias of {len(owners)} {self.kind}s: "
                                       f"{', '.join(sorted(o.name for o in owners))}; use one of their names")
            close = difflib.get_close_matches(name, list(self.entries), n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UnknownNameError(
                f"unknown {self.kind} {name!r}{hint} (known: {', '.join(sorted(self.entries))})"
            ) from None

    def view(self) -> Mapping[str, Any]:
        self.load_entry_points()
        return MappingProxyType(self.entries)


#: (kind, name) -> the normalized name of the distribution whose entry point registered it
_DISTRIBUTION_NAMES: dict[tuple[str, str], str] = {}
_METHODS = _Registry("method", METHOD_GROUP, {})
_PROBLEMS = _Registry("problem", PROBLEM_GROUP, {})


def register_method(method: Method, *, replace: bool = False) -> Method:
    """Add ``method`` under ``method.name``. A name clash raises unless ``replace`` is true."""
    _METHODS.register(method, replace)
    return method


def register_problem(problem: Problem | ProblemFactory, *, replace: bool = False) -> Problem | ProblemFactory:
    """Add a problem (or a family of problems) under its name. A name clash raises unless ``replace``."""
    _PROBLEMS.register(problem, replace)
    return problem


def unregister(kind: str, name: str) -> None:
    """Remove a name from a registry (``kind`` is ``"method"`` or ``"problem"``); for tests and notebooks."""
    registry = {"method": _METHODS, "problem": _PROBLEMS}[kind]
    registry.load_entry_points()
    with registry.lock:
        registry.entries.pop(name, None)


def restore(kind: str, name: str, entry: Any) -> None:
    """Put back an entry (a plugin, or an :class:`Unavailable`) exactly as :func:`methods`/:func:`problems`
    returned it; for code that swaps a registration temporarily."""
    registry = {"method": _METHODS, "problem": _PROBLEMS}[kind]
    with registry.lock:
        registry.entries[name] = entry


def distribution(kind: str, name: str) -> str | None:
    """``"<distribution> <version>"`` of the installed package whose entry point registered the method or
    problem ``name`` (``kind`` is ``"method"`` or ``"problem"``); ``None`` for a run-time registration."""
    registry = {"method": _METHODS, "problem": _PROBLEMS}[kind]
    registry.load_entry_points()
    with registry.lock:
        entry, dist = registry.distributions.get(name, (None, None))
        # a run-time registration that replaced the entry point's object has no distribution
        return dist if entry is not None and registry.entries.get(name) is entry else None


#: the distribution of this package: what it registers (the built-in methods and problems) is not a plugin's
OWN_DISTRIBUTION = "gear-harness"


def from_plugin(kind: str, name: str) -> bool:
    """Whether the method or problem ``name`` was registered by the entry point of another distribution than
    this package's (:data:`OWN_DISTRIBUTION`): a third-party plugin, whose code the harness does not vouch for.
    A run-time registration (:func:`register_method`, :func:`register_problem`) is not: it is the caller's own."""
    registry = {"method": _METHODS, "problem": _PROBLEMS}[kind]
    registry.load_entry_points()
    with registry.lock:
        entry, _ = registry.distributions.get(name, (None, None))
        if entry is None or registry.entries.get(name) is not entry:
            return False
    ep_dist = _DISTRIBUTION_NAMES.get((kind, name))
    return ep_dist != _normalized(OWN_DISTRIBUTION)


def methods() -> Mapping[str, Method | Unavailable]:
    """All registered methods by name, read-only; unloadable plugins appear as :class:`Unavailable`."""
    return _METHODS.view()


def problems() -> Mapping[str, ProblemFactory | Unavailable]:
    """All registered problem families by name, read-only."""
    return _PROBLEMS.view()


@dataclass(frozen=True)
class Variant:
    """Derived method names: ``"<base><suffix>"`` names the registered method ``base`` in another form,
    ``build(base)``, for a base with the capability ``trait`` (a field of its
    :class:`~gear_harness.core.Capabilities`). Registered with :func:`register_variant`; the registry knows
    nothing else of what a variant does.

    ``refusal(name)``: why the method ``name`` (without the ``trait``) has no such form; ``does``: what the form
    does, for the error naming the methods that have it (``"methods that can <does>: ..."``).
    """

    suffix: str
    build: Callable[[Method], Method]
    trait: str
    refusal: Callable[[str], str]
    does: str

    def bases(self) -> list[str]:
        """The names of the registered methods that can take this form (those with the ``trait``), sorted."""
        return sorted(name for name, method in methods().items() if has_trait(method, self.trait))


def has_trait(method: Any, trait: str) -> bool:
    """Whether ``method`` is a :class:`~gear_harness.core.Method` whose capabilities have ``trait`` (a field of
    :class:`~gear_harness.core.Capabilities`) set; ``False`` for an :class:`Unavailable` entry and for a method
    whose ``capabilities`` raises (its rows and its listing say why)."""
    if not isinstance(method, Method):
        return False
    try:
        return bool(getattr(method.capabilities, trait))
    except Exception:  # noqa: BLE001 - a plugin's hook that raises costs its own rows only
        return False


#: suffix -> the variant it names (see :func:`register_variant`)
_VARIANTS: dict[str, Variant] = {}
#: derived name -> (the base method, its derived form), see :func:`get_method`
_DERIVED: dict[str, tuple[Method, Method]] = {}


def register_variant(variant: Variant) -> Variant:
    """Let ``"<name><variant.suffix>"`` name a derived form of each registered method that can take it (see
    :class:`Variant` and :func:`get_method`); registering a suffix again replaces it. The package registers
    ``"+restart"`` (:mod:`gear_harness.switching`) when it is imported."""
    with _METHODS.lock:
        _VARIANTS[variant.suffix] = variant
        for name in [name for name in _DERIVED if name.endswith(variant.suffix)]:
            del _DERIVED[name]
    return variant


def get_method(name: str) -> Method | Unavailable:
    """The method registered as ``name``, or the one that has ``name`` among its ``aliases``;
    :class:`UnknownNameError` with suggestions when there is none.

    A name ending in the suffix of a :class:`Variant` (:func:`register_variant`), and not registered itself,
    is the derived form of the registered method it starts with; ``"<name>+restart"`` is the method ``name``
    restarted at the switches of each problem (:class:`gear_harness.switching.RestartedMethod`), for a method
    with the ``terminal_events`` trait. A derived form is not registered (:func:`methods` does not list it)
    but made on first use and kept, so that every lookup gives the same object while the base's
    registration stays the same. An unavailable base gives an :class:`Unavailable` with its reason; an
    unknown one, or one without the variant's trait, :class:`UnknownNameError` naming the methods that have it.
    """
    for suffix, variant in list(_VARIANTS.items()):
        if name.endswith(suffix) and name not in _METHODS.view():
            return _derived(variant, name[: -len(suffix)])
    return _METHODS.get(name)


def _derived(variant: Variant, base_name: str) -> Method | Unavailable:
    name = base_name + variant.suffix
    try:
        base = _METHODS.get(base_name)
    except UnknownNameError as exc:
        raise UnknownNameError(f"unknown method {name!r}: {exc}; methods that can {variant.does}: "
                               f"{', '.join(variant.bases()) or 'none'}") from None
    if isinstance(base, Unavailable):
        return Unavailable(name, base.reason, base.origin)
    if not has_trait(base, variant.trait):
        raise UnknownNameError(f"unknown method {name!r}: {variant.refusal(base_name)}")
    with _METHODS.lock:
        cached = _DERIVED.get(name)
        if cached is None or cached[0] is not base:
            cached = _DERIVED[name] = (base, variant.build(base))
        return cached[1]


def terminal_event_methods() -> list[str]:
    """The names of the registered methods with the ``terminal_events`` trait (those that can stop at an
    event, and so restart there: ``"<name>+restart"``, see :func:`get_method`), sorted."""
    return sorted(name for name, method in methods().items() if has_trait(method, "terminal_events"))


def get_problem_factory(name: str) -> ProblemFactory | Unavailable:
    """The problem family registered as ``name`` (not built); :class:`UnknownNameError` when there is none."""
    return _PROBLEMS.get(name)


def available_problem_factory(name: str) -> ProblemFactory:
    """The problem family ``name``, ready to build: :class:`UnknownNameError` when there is none,
    ``RuntimeError`` naming the reason when its plugin is unavailable."""
    factory = _PROBLEMS.get(name)
    if isinstance(factory, Unavailable):
        raise RuntimeError(f"problem {name!r} is unavailable: {factory.reason}")
    return factory


def get_problem(spec: str, **params: Any) -> Problem:
    """Build the problem ``spec`` with ``params``.

    ``spec`` is a name, optionally with parameters as on the command line:
    ``"gear-pair:backlash=poly7,Omega=0.8"``; keyword arguments override those.
    """
    name, spec_params = parse_spec(spec)
    return available_problem_factory(name)(**{**spec_params, **params})


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    """Split ``"name:key=value,key=value"`` into the name and a dict of (string) values."""
    name, _, rest = spec.partition(":")
    params: dict[str, str] = {}
    if rest:
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise ValueError(f"bad parameter {item!r} in {spec!r}: expected key=value")
            if key.strip() in params:
                raise ValueError(f"parameter {key.strip()!r} is given twice in {spec!r}: give each parameter once")
            params[key.strip()] = value.strip()
    if not name.strip():
        raise ValueError(f"empty problem name in {spec!r}")
    return name.strip(), params
