"""Where a result comes from: versions of the harness and of every library that computes, the lock they were
installed from, the BLAS/OpenMP thread pools, and the CPU."""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import re
import subprocess
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, distributions, version
from pathlib import Path
from typing import Any

#: the checkout holding this package (None of the lock files are there in a regular, non-editable install)
CHECKOUT = Path(__file__).resolve().parent.parent
#: the lock files scripts/bootstrap.sh installs from and `make lock` writes, relative to the checkout: their pins
#: are what this environment should hold
INSTALLED_LOCKS = ("requirements/lock.txt", "requirements/heyoka.txt")
#: the lock of the CVODE binding's build environment (hashed; its pins are not installed in the environment)
BUILD_LOCKS = ("requirements/scikits-odes-build.txt",)
#: a pin of a lock file: ``name==version`` at the start of a line
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;\\]+)", re.MULTILINE)
#: what :func:`thread_pools` records of each pool threadpoolctl finds
POOL_KEYS = ("user_api", "internal_api", "num_threads", "version", "library", "architecture")


def distribution_version(dist: str) -> str | None:
    """The installed version of the distribution ``dist`` (``"numpy"``, ``"gear-harness"``); None when absent."""
    try:
        return version(dist)
    except PackageNotFoundError:
        return None


def git_commit(root: Path = Path(__file__).resolve().parent.parent) -> str | None:
    """The commit of the work tree at ``root``, with ``+dirty`` when tracked code (anything outside results/)
    differs from it."""
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=5, check=True).stdout.strip()
        # generated reports under results/ do not make the code dirty: `make reports` rewrites them as it goes
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":(exclude)results"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def commit_sentence(commit: str | None) -> str:
    """``commit`` (a :func:`git_commit`) as a report's sentence: "Commit <hash>, a clean work tree." or "Commit
    <hash>, with uncommitted changes to its code: regenerate from a clean commit before publishing it."."""
    if not commit:
        return "Not a git checkout: no commit recorded."
    if commit.endswith("+dirty"):
        return (f"Commit {commit.removesuffix('+dirty')}, with uncommitted changes to its code: regenerate from a "
                "clean commit before publishing it.")
    return f"Commit {commit}, a clean work tree."


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def sundials_version() -> str | None:
    """The version of the installed SUNDIALS headers (what scikits.odes builds against), if any."""
    for path in ("/usr/include/sundials/sundials_config.h", "/usr/local/include/sundials/sundials_config.h"):
        try:
            with open(path) as fh:
                for line in fh:
                    if line.startswith("#define SUNDIALS_VERSION "):
                        return line.split()[2].strip('"')
        except OSError:
            continue
    return None


@lru_cache(maxsize=1)
def scikits_odes_realtype() -> str | None:
    """The C type the installed scikits.odes declares for SUNDIALS' ``sunrealtype`` ("double" for the build
    that scripts/bootstrap.sh makes, "float" for PyPI's 2.7.0, which rounds to single precision), read from its
    ``c_sundials.pxd``; None when scikits.odes is not installed or the declaration is not found."""
    try:
        spec = importlib.util.find_spec("scikits.odes.sundials")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    for folder in spec.submodule_search_locations:
        try:
            text = (Path(folder) / "c_sundials.pxd").read_text()
        except OSError:
            continue
        found = re.search(r"^\s*ctypedef\s+(.+?)\s+sunrealtype\s*$", text, re.MULTILINE)
        if found:
            return found.group(1)
    return None


def scikits_odes_build() -> str | None:
    """scikits.odes' version with the precision it was built for, for instance ``2.7.0 (sunrealtype double)``."""
    installed = distribution_version("scikits.odes")
    if installed is None:
        return None
    realtype = scikits_odes_realtype()
    return f"{installed} (sunrealtype {realtype})" if realtype else installed


@lru_cache(maxsize=1)
def scikit_sundae_build() -> str | None:
    """scikit-sundae's version with the SUNDIALS it bundles and that build's precision, for instance
    ``1.2.0 (SUNDIALS 7.9.0, sunrealtype double)``, read from the wheel's ``py_config.pxi`` (written by its
    setup.py from the bundled ``sundials_config.h``) without importing it; None when it is not installed."""
    installed = distribution_version("scikit-sundae")
    if installed is None:
        return None
    try:
        spec = importlib.util.find_spec("sksundae")
    except (ImportError, ValueError):
        spec = None
    config: dict[str, str] = {}
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        try:
            text = (Path(folder) / "py_config.pxi").read_text()
        except OSError:
            continue
        config = dict(re.findall(r'^\s*(SUNDIALS_\w+)\s*=\s*"([^"]*)"', text, re.MULTILINE))
        break
    if not config:
        return installed
    return (f"{installed} (SUNDIALS {config.get('SUNDIALS_VERSION', '?')}, "
            f"sunrealtype {config.get('SUNDIALS_FLOAT_TYPE', '?')})")


def normalize(name: str) -> str:
    """A distribution name in the normalized form of PEP 503 (``Scikits.ODES`` and ``scikits_odes`` alike
    ``scikits-odes``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lock_pins(text: str) -> dict[str, str]:
    """The pins ``name==version`` of a lock file's text, by normalized name (:func:`normalize`)."""
    return {normalize(name): pinned for name, pinned in _PIN.findall(text)}


def lock_differences(pins: dict[str, str]) -> list[str]:
    """Each pin the installed distributions do not match, as ``name==version (installed X)`` or
    ``name==version (not installed)``; empty when this environment holds every pin."""
    versions: dict[str, str] = {}
    for dist in distributions():  # the first on the path wins, as for importlib.metadata.version
        versions.setdefault(normalize(dist.metadata["Name"] or ""), dist.version)
    found = []
    for name, pinned in sorted(pins.items()):
        installed = versions.get(name)
        if installed != pinned:
            found.append(f"{name}=={pinned} ({'not installed' if installed is None else f'installed {installed}'})")
    return found


def lock_state(root: Path = CHECKOUT) -> dict[str, Any] | None:
    """The lock files under ``root``: ``{"files": {path: sha256 of its bytes}, "differs": [...]}``, ``differs``
    listing each pin of :data:`INSTALLED_LOCKS` this environment does not hold (:func:`lock_differences`; the
    extra heyoka's pins where its wheel did not install); None when ``root`` has none of the files (a regular
    install, away from the checkout)."""
    files, pins = {}, {}
    for relative in (*INSTALLED_LOCKS, *BUILD_LOCKS):
        try:
            data = (root / relative).read_bytes()
        except OSError:
            continue
        files[relative] = hashlib.sha256(data).hexdigest()
        if relative in INSTALLED_LOCKS:
            pins.update(lock_pins(data.decode("utf-8")))
    if not files:
        return None
    return {"files": files, "differs": lock_differences(pins)}


def thread_pools() -> list[dict[str, Any]]:
    """The BLAS and OpenMP thread pools loaded in this process (NumPy's and SciPy's BLAS are loaded first), as
    threadpoolctl finds them: per pool the keys :data:`POOL_KEYS` (``library``: the file name of the shared
    library; ``architecture``: the kernel OpenBLAS chose, None for the others)."""
    import numpy  # noqa: F401 - loads NumPy's BLAS
    import scipy.linalg  # noqa: F401 - loads SciPy's BLAS and LAPACK
    from threadpoolctl import threadpool_info

    return [{"user_api": pool.get("user_api"), "internal_api": pool.get("internal_api"),
             "num_threads": pool.get("num_threads"), "version": pool.get("version"),
             "library": Path(pool["filepath"]).name if pool.get("filepath") else None,
             "architecture": pool.get("architecture")} for pool in threadpool_info()]


def gear_kernel() -> str:
    """The step loop the registry's ``gear`` runs: ``compiled <sha256 of methods/gear_kernel.pyx>`` or
    ``python (why)`` (:func:`gear_harness.methods.gear.kernel_identity`; imported when asked, since the engine
    does not import the methods)."""
    gear = importlib.import_module("gear_harness.methods.gear")
    why = gear.compiled_kernel_status()
    return gear.kernel_identity() if why is None else f"python ({why})"


@lru_cache(maxsize=1)
def provenance() -> dict[str, Any]:
    """A dict of versions and machine facts, recorded with every run: ``lock`` is :func:`lock_state`,
    ``threadpools`` :func:`thread_pools` in the process that records it (the one that starts the run)."""
    return {
        "harness_version": distribution_version("gear-harness"),
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "numpy": distribution_version("numpy"),
        "scipy": distribution_version("scipy"),
        "pandas": distribution_version("pandas"),
        "scikits_odes": scikits_odes_build(),
        "sundials": sundials_version(),
        "scikit_sundae": scikit_sundae_build(),
        "gear_kernel": gear_kernel(),
        "cpu": _cpu(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "lock": lock_state(),
        "threadpools": thread_pools(),
    }
