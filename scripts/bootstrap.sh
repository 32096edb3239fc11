#!/usr/bin/env bash
# Builds .venv for gear-harness on a Debian/Ubuntu machine: SUNDIALS from Debian when we are root, then the exact
# versions of the lock files under requirements/ (written by `make lock`; every file checked against its sha256,
# wheels only, no dependency resolved here), the project itself (editable, built by the locked setuptools), and the
# CVODE binding, scikits.odes 2.7.0, when SUNDIALS is there. requirements/lock.txt holds the dependencies with the
# extras dev, distributed and sundae; requirements/heyoka.txt the extra heyoka, installed when its wheels install here.
# An existing .venv is synced to the lock: each version that differs is replaced (packages the lock does not name
# are left alone). Without SUNDIALS (not root, apt step skipped) everything but the CVODE methods works; they are
# listed as unavailable with the install hint. In CI (CI=true) a missing SUNDIALS is an error.
#
# Why scikits.odes is built here from its sdist, patched: scikits.odes 2.7.0 declares
# `ctypedef float sunrealtype` in scikits/odes/sundials/c_sundials.pxd, while Debian's SUNDIALS 6.4 is built
# in double precision. Cython then converts every value the binding hands to CVODE through a C float: each
# Jacobian entry, scalar rtol/atol, output and stop times, root values (issue 7 measured E5's err_final off by
# up to 1e8 against CVODE driven from C). The one-line patch declares `double`, which is what the library uses;
# with it, the binding reproduces a C driver of CVODE bit for bit (tests/test_cvode_fidelity.py). scikits.odes
# 3.x needs SUNDIALS 7, which Debian 12 does not ship; move to it (and drop the patch) once the platform does.
# With SUNDIALS 7 or later installed it takes scikits.odes 3.x from PyPI instead (CVODE_BINDING=newer), unpatched;
# the methods' load-time self-check (methods/cvode.py) decides whether it is used. CVODE_BINDING=pypi installs
# PyPI's 2.7.0 as it is: the self-check then refuses it, which is how that check is tried by hand.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
VENV=.venv
SUNDIALS_HEADER=${SUNDIALS_HEADER:-/usr/include/cvode/cvode.h}  # overridable, to try the path without SUNDIALS
# scikits.odes 2.7.x builds against SUNDIALS 6.x (Debian 12: 6.4); 3.x needs SUNDIALS 7 and fails here
SCIKITS_ODES_VERSION=2.7.0
SCIKITS_ODES_SHA256=a71e19e1485893754ae8c050668232fcc694f17b83602e75fbebf7bf9f975e1e  # its sdist on PyPI
LOCK=requirements/lock.txt
HEYOKA_LOCK=requirements/heyoka.txt
SCIKITS_ODES_BUILD_LOCK=requirements/scikits-odes-build.txt  # its build environment
# the lock's exact files only: --no-deps (the lock holds every transitive dependency), no sdist built
install_locked() { "$VENV/bin/python" -m pip install --quiet --require-hashes --no-deps --only-binary :all: -r "$1"; }
# patched: 2.7.0 from its sdist, sunrealtype declared double (SUNDIALS 6); newer: scikits.odes 3.x (SUNDIALS 7+);
# pypi: PyPI's 2.7.0 as it is (refused by the self-check). The default follows the installed SUNDIALS.
sundials_major() { sed -n 's/^#define SUNDIALS_VERSION_MAJOR \([0-9]*\).*/\1/p' /usr/include/sundials/sundials_config.h 2>/dev/null; }
sundials_version() { sed -n 's/^#define SUNDIALS_VERSION "\(.*\)".*/\1/p' /usr/include/sundials/sundials_config.h 2>/dev/null; }
installed_version() { "$VENV/bin/python" -c "import importlib.metadata as m; print(m.version('$1'))" 2>/dev/null; }

# The patched binding: download the sdist, check its hash, declare sunrealtype double, build and install it.
install_patched_scikits_odes() (
  set -euo pipefail
  work=$(mktemp -d)
  trap 'rm -rf "$work"' EXIT
  "$VENV/bin/python" -m pip download --quiet --no-deps --no-binary scikits.odes \
    "scikits.odes==$SCIKITS_ODES_VERSION" -d "$work" || return 1
  sdist="$work/scikits.odes-$SCIKITS_ODES_VERSION.tar.gz"
  if ! echo "$SCIKITS_ODES_SHA256  $sdist" | sha256sum --check --quiet; then
    echo "bootstrap: the scikits.odes $SCIKITS_ODES_VERSION sdist does not have the expected sha256" >&2
    return 1
  fi
  tar -xzf "$sdist" -C "$work" || return 1
  tree="$work/scikits.odes-$SCIKITS_ODES_VERSION"
  pxd="$tree/scikits/odes/sundials/c_sundials.pxd"
  sed -i 's/^\(\s*\)ctypedef float sunrealtype$/\1ctypedef double sunrealtype/' "$pxd"
  if ! grep -q '^\s*ctypedef double sunrealtype$' "$pxd" || grep -q 'ctypedef float sunrealtype' "$pxd"; then
    echo "bootstrap: could not patch sunrealtype to double in $pxd" >&2
    return 1
  fi
  echo "bootstrap: patched $pxd: ctypedef float sunrealtype -> ctypedef double sunrealtype"
  # built in an isolated environment of the locked build requirements; its dependencies are in the lock already
  "$VENV/bin/python" -m pip install --quiet --no-deps --build-constraint "$SCIKITS_ODES_BUILD_LOCK" "$tree"
)

# The binding is (re)built when it is missing or still declares float (an earlier, unpatched install).
binding_needs_build() {
  local pxd
  pxd=$("$VENV/bin/python" -c 'import pathlib, scikits.odes.sundials as s; print(pathlib.Path(s.__file__).parent / "c_sundials.pxd")' 2>/dev/null) || return 0
  "$VENV/bin/python" -c 'import scikits.odes.sundials.cvode' 2>/dev/null || return 0
  [[ $CVODE_BINDING == patched ]] && grep -q 'ctypedef float sunrealtype' "$pxd" && return 0
  return 1
}

if [[ -f $SUNDIALS_HEADER ]]; then
  echo "bootstrap: SUNDIALS $(sundials_version || true) found at $SUNDIALS_HEADER (apt step skipped)"
else
  if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    echo "bootstrap: SUNDIALS not found at $SUNDIALS_HEADER; installing libsundials-dev with apt-get"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libsundials-dev >/dev/null
    echo "bootstrap: libsundials-dev installed (SUNDIALS $(sundials_version))"
  else
    echo "bootstrap: SUNDIALS is missing; to enable the CVODE methods run:"
    echo "    sudo apt-get install libsundials-dev && make install-cvode"
    echo "bootstrap: going on without SUNDIALS"
  fi
fi
if [[ ${CI:-} == true && ! -f $SUNDIALS_HEADER ]]; then
  echo "bootstrap: CI=true but SUNDIALS ($SUNDIALS_HEADER) is missing: the CVODE tests must run in CI" >&2
  exit 1
fi

if [[ -x $VENV/bin/python ]]; then
  echo "bootstrap: $VENV exists, reused ($("$VENV/bin/python" --version))"
else
  echo "bootstrap: creating $VENV with $PYTHON ($("$PYTHON" --version))"
  "$PYTHON" -m venv "$VENV"
fi
echo "bootstrap: installing $LOCK into $VENV (exact versions; what differs from it is replaced)"
install_locked "$LOCK"
# A gear_harness.egg-info left in the checkout by an older build (pip install ., setup.py) holds old entry
# points; Python reads it before the installed metadata whenever the checkout is on sys.path (python -m
# pytest here), so it goes.
if [[ -e gear_harness.egg-info ]]; then
  echo "bootstrap: removing a stale gear_harness.egg-info from the checkout"
  rm -rf gear_harness.egg-info
fi
echo "bootstrap: installing gear-harness into $VENV (editable; its dependencies are the lock's)"
# no build isolation: the locked setuptools builds it, rather than whichever one the registry serves today, and
# the locked Cython, NumPy and SciPy build the compiled Gear kernel (setup.py; optional, see below)
"$VENV/bin/python" -m pip install --quiet --no-deps --no-build-isolation -e .
# The compiled Gear kernel (methods/gear_kernel.pyx): without it `gear` runs the Python kernel and says so; in CI,
# where the two kernels are compared, that is an error here
kernel=$("$VENV/bin/python" -c 'from gear_harness.methods.gear import compiled_kernel_status as s; print(s() or "ok")' 2>&1 | tail -1) \
  || kernel="the check crashed: ${kernel:-no output}"
echo "bootstrap: the compiled Gear kernel: $kernel"
if [[ ${CI:-} == true && $kernel != ok ]]; then
  echo "bootstrap: CI=true but the compiled Gear kernel is not usable: its tests must run in CI" >&2
  exit 1
fi
# The heyoka method's library, the extra gear-harness[heyoka], from its wheel (heyoka's newest releases are sdists
# that would need LLVM to build). Without it the method is listed as unavailable; in CI (CI=true), where its tests
# must run, that is an error here rather than a puzzle in the test log.
if install_locked "$HEYOKA_LOCK"; then
  echo "bootstrap: heyoka $(installed_version heyoka) installed from $HEYOKA_LOCK (the heyoka method)"
elif [[ ${CI:-} == true ]]; then
  echo "bootstrap: CI=true but heyoka could not be installed from $HEYOKA_LOCK: the heyoka tests must run in CI" >&2
  exit 1
else
  echo "bootstrap: heyoka could not be installed from $HEYOKA_LOCK, skipped (the heyoka method is listed as"
  echo "    unavailable); to try again: bash scripts/bootstrap.sh"
fi
if [[ -z ${CVODE_BINDING:-} ]]; then
  major=$(sundials_major)
  CVODE_BINDING=$([[ -n $major && $major -ge 7 ]] && echo newer || echo patched)
fi
if [[ ! -f $SUNDIALS_HEADER ]]; then
  echo "bootstrap: no SUNDIALS, so no CVODE binding (build skipped; the CVODE methods are listed as unavailable)"
elif ! binding_needs_build; then
  if [[ $CVODE_BINDING == patched ]]; then
    echo "bootstrap: scikits.odes $(installed_version scikits.odes) already built against double precision, build skipped"
  else
    echo "bootstrap: scikits.odes $(installed_version scikits.odes) already installed ($CVODE_BINDING), build skipped"
  fi
else
  echo "bootstrap: building scikits.odes $SCIKITS_ODES_VERSION ($CVODE_BINDING) against SUNDIALS (a few minutes, once)"
  if [[ $CVODE_BINDING == pypi ]]; then
    built() { "$VENV/bin/python" -m pip install --quiet --force-reinstall --no-deps \
      --build-constraint "$SCIKITS_ODES_BUILD_LOCK" "scikits.odes==$SCIKITS_ODES_VERSION"; }
  elif [[ $CVODE_BINDING == newer ]]; then
    # SUNDIALS 7 or later: scikits.odes 3.x builds there; the self-check below decides whether it is used
    built() { "$VENV/bin/python" -m pip install --quiet 'scikits.odes>=3'; }
  else
    built() { install_patched_scikits_odes; }
  fi
  if ! built; then
    if [[ ${CI:-} == true ]]; then
      echo "bootstrap: scikits.odes $SCIKITS_ODES_VERSION failed to build in CI" >&2
      exit 1
    fi
    echo "bootstrap: the CVODE binding could not be downloaded, checked or built (see above); going on without CVODE"
  fi
fi
if [[ -f $SUNDIALS_HEADER ]]; then
  # the methods' own load-time self-check (a binding that rounds to float32 is refused)
  status=$("$VENV/bin/python" -c 'from gear_harness.methods.cvode import cvode_bdf; print(cvode_bdf.availability() or "ok")' 2>&1 | tail -1) \
    || status="the self-check crashed: ${status:-no output}"
  echo "bootstrap: cvode-bdf: $status"
  if [[ ${CI:-} == true && $status != ok ]]; then
    echo "bootstrap: the CVODE methods must be available in CI" >&2
    exit 1
  fi
fi
# every installed package's own requirements are met: a lock that misses a transitive dependency fails here
if ! unmet=$("$VENV/bin/python" -m pip check); then
  echo "$unmet" >&2
  if [[ ${CI:-} == true ]]; then
    echo "bootstrap: the installed packages' requirements are not met (above): refresh the lock (make lock)" >&2
    exit 1
  fi
  echo "bootstrap: the installed packages' requirements are not met (above); going on"
fi
touch "$VENV/.bootstrapped"
echo "bootstrap: $VENV ready; run 'source $VENV/bin/activate' once per shell for gear-harness and python"
