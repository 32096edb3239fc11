# The two commands of the README: `make reproduce` and `make test`. Both build .venv first if needed.
VENV := .venv
PY := $(VENV)/bin/python
# The lock files scripts/bootstrap.sh installs from (`make lock` writes them): lock.txt, pyproject.toml's
# dependencies with the extras dev, distributed and sundae; heyoka.txt, the extra heyoka (wheels only, allowed to fail);
# scikits-odes-build.txt, the build environment of the patched CVODE binding
LOCKS := requirements/lock.txt requirements/heyoka.txt requirements/scikits-odes-build.txt

.PHONY: venv lock reproduce dynamics test bench reports lint install-cvode clean

# the compiled Gear kernel is built by the editable install (setup.py): a changed .pyx builds it again
$(VENV)/.bootstrapped: pyproject.toml setup.py methods/gear_kernel.pyx scripts/bootstrap.sh $(LOCKS)
	bash scripts/bootstrap.sh

## build .venv only (gear-harness installed editable, with its dev tools); then `source .venv/bin/activate`
venv: $(VENV)/.bootstrapped

# The lock is written by uv's `pip compile` (pinned below, installed into .venv by this target alone): it resolves
# for a named target platform from any machine (--python-version, --python-platform), reads pyproject.toml's
# dependencies and extras without building the project, and writes pip's own requirements format with the
# sha256 of every file of each pinned version, so installing from the lock needs nothing but pip, whichever pip a
# new venv has (--require-hashes). pip-tools and `pip lock` resolve only for the interpreter they run in (and
# pip-tools follows pip's internals from release to release); pip's pylock.toml support is experimental, and the
# pip of a new Python 3.11 venv (23.2) does not read it.
UV_VERSION := 0.13.8
# the platform CI runs: Debian 12 (glibc 2.36), CPython 3.11, x86_64
LOCK_TARGET := --python-version 3.11 --python-platform x86_64-manylinux_2_36
# `make lock LOCK_UPGRADE=` keeps every pin that pyproject.toml still allows (the default takes the newest)
LOCK_UPGRADE ?= --upgrade
# scikits.odes 2.7.0's own [build-system] requires (its sdist, whose sha256 scripts/bootstrap.sh checks)
SCIKITS_ODES_BUILD := 'setuptools<=64.0.0' wheel 'cython<3.0.0a8'
UV_COMPILE = $(VENV)/bin/uv pip compile --quiet --no-header --generate-hashes --only-binary :all: \
	$(LOCK_TARGET) $(LOCK_UPGRADE)
# $(call lock_header,file,what it pins): the lines above the pins of a lock file
lock_header = { printf '%s\n' '\# $(1): $(2).' \
	'\# Each version with the sha256 of every file of it. Written by `make lock` (uv $(UV_VERSION)); do not edit.' \
	'\# Target platform: Debian 12, CPython 3.11, x86_64 ($(LOCK_TARGET)): what CI runs.'; \
	grep -v '^\#' $(1); } > $(1).new && mv $(1).new $(1)

## write the lock files requirements/*.txt from pyproject.toml (then `make venv` installs them; commit them)
lock:
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet "uv==$(UV_VERSION)"
	mkdir -p requirements
	echo pip | $(UV_COMPILE) pyproject.toml - --extra dev --extra distributed --extra sundae -o requirements/lock.txt
	$(call lock_header,requirements/lock.txt,the dependencies of pyproject.toml with its extras dev + \
	distributed + sundae (every transitive dependency; pip too))
	$(PY) -c "import tomllib; extras = tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']; \
	  print(*extras['heyoka'], sep='\n')" \
	  | $(UV_COMPILE) - -c requirements/lock.txt -o requirements/heyoka.txt
	$(call lock_header,requirements/heyoka.txt,the extra heyoka (with what it needs; what it shares with lock.txt at the \
	versions of lock.txt))
	printf '%s\n' $(SCIKITS_ODES_BUILD) "$$(grep -o '^numpy==[^ ]*' requirements/lock.txt)" \
	  | $(UV_COMPILE) - -o requirements/scikits-odes-build.txt
	$(call lock_header,requirements/scikits-odes-build.txt,the build environment of the patched scikits.odes \
	(its build requirements; NumPy at the version of lock.txt))

## reproduce Wang & Wen (2006) whole -> results/wang-wen-2006/report.md (Table 1, Figure 3, a verdict per claim;
## 12 minutes on 2 cores from an empty store, every timing in three interleaved rounds; resumes)
reproduce: $(VENV)/.bootstrapped
	$(VENV)/bin/gear-harness reproduce wang-wen-2006

## the gear pair's frequency response swept (jumps, regimes, bifurcations, the solver comparison)
## -> results/gear-dynamics/report.md (about an hour on 2 cores, two points at once, from an empty
## results/sweeps.sqlite: the report's own sweeps took 17 min, the comparison's ladders 48 min on a loaded machine with
## its reference stored; resumes)
dynamics: $(VENV)/.bootstrapped
	$(VENV)/bin/gear-harness dynamics --jobs 2

## run the test suite
test: $(VENV)/.bootstrapped
	$(PY) -m pytest

## the Gear benchmark, both kernels, against CVODE, LSODA and SciPy's BDF -> results/benchmarks/gear.md (about 10 minutes)
bench: $(VENV)/.bootstrapped
	$(PY) benchmarks/gear_bench.py

## regenerate every committed report under results/ (about an hour and a half on 2 cores; resumes where it stopped)
reports: $(VENV)/.bootstrapped
	bash scripts/reports.sh

## lint the code
lint: $(VENV)/.bootstrapped
	$(VENV)/bin/ruff check .

## build the CVODE binding (scikits.odes 2.7.0, patched to double precision: see scripts/bootstrap.sh)
## once SUNDIALS (libsundials-dev) is installed
install-cvode:
	rm -f $(VENV)/.bootstrapped
	bash scripts/bootstrap.sh

clean:
	rm -rf $(VENV) results/harness.sqlite* results/stiff.sqlite* results/gear-pair.sqlite* results/.cache
