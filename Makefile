# The two commands of the README: `make reproduce` and `make test`. Both build .venv first if needed.
VENV := .venv
PY := $(VENV)/bin/python

.PHONY: venv reproduce dynamics test bench reports lint install-cvode clean

$(VENV)/.bootstrapped: pyproject.toml scripts/bootstrap.sh
	bash scripts/bootstrap.sh

## build .venv only (gear-harness installed editable, with its dev tools); then `source .venv/bin/activate`
venv: $(VENV)/.bootstrapped

## reproduce Wang & Wen (2006) whole -> results/wang-wen-2006/report.md (Table 1, Figure 3, a verdict per claim)
reproduce: $(VENV)/.bootstrapped
	$(VENV)/bin/gear-harness reproduce wang-wen-2006

## the gear pair's frequency response swept (jumps, regimes, bifurcations, the solver comparison)
## -> results/gear-dynamics/report.md (17 minutes on 2 cores, two points at once, from an empty results/sweeps.sqlite;
## resumes)
dynamics: $(VENV)/.bootstrapped
	$(VENV)/bin/gear-harness dynamics --jobs 2

## run the test suite
test: $(VENV)/.bootstrapped
	$(PY) -m pytest

## the Gear benchmark against CVODE and SciPy's BDF -> results/benchmarks/gear.md (about 3 minutes)
bench: $(VENV)/.bootstrapped
	$(PY) benchmarks/gear_bench.py

## regenerate every committed report under results/ (about an hour on 2 cores; resumes where it stopped)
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
	rm -rf $(VENV) results/harness.sqlite* results/.cache
