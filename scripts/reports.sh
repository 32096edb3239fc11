#!/usr/bin/env bash
# Regenerates every committed report under results/ (`make reports`): the paper reproduced (`make reproduce`), the
# stiff test set, the gear pair, the three benchmarks and the fault campaign. Cells are stored in results/harness.sqlite as
# they finish, so an interrupted run resumes where it stopped (`make clean` empties the store first). The stiff
# set and the gear pair have stores of their own (results/stiff.sqlite, results/gear-pair.sqlite): a report's
# query names problems, and in the shared store `-p rober` or `-p gear-pair` would also take the reproduction's
# cells of those problems (its other tolerances, its gear-pair:settle_periods=10).
# About two hours on 2 cores (the reproduction 12-15 min, the frequency response with its solver ladders an hour); commit from a clean work tree, so that the reports' provenance names the commit.
set -euo pipefail
cd "$(dirname "$0")/.."
GH=.venv/bin/gear-harness
PY=.venv/bin/python
RTOLS=1e-4,1e-6,1e-8,1e-10
STIFF=(-p rober -p hires -p vdpol -p vdpolm -p orego -p e5 -p pollu)
STIFF_METHODS=(-m scipy-radau -m scipy-bdf -m scipy-lsoda -m cvode-bdf -m gear)

echo "reports: the paper reproduced (results/wang-wen-2006)"
$GH reproduce wang-wen-2006

echo "reports: the gear pair's frequency response (results/gear-dynamics)"
$GH dynamics --jobs 2

echo "reports: the stiff test set (results/stiff)"
$GH run --db results/stiff.sqlite "${STIFF[@]}" "${STIFF_METHODS[@]}" --rtol "$RTOLS" --repeats 3
$GH report --db results/stiff.sqlite --name stiff "${STIFF[@]}" "${STIFF_METHODS[@]}" --replace \
  --title "The IVP Test Set's stiff problems against their published references"

echo "reports: the gear pair, both backlash models (results/gear-pair)"
$GH run --db results/gear-pair.sqlite -p gear-pair -p gear-pair:backlash=exact --rtol "$RTOLS" --h 0.1,0.01 --repeats 3
$GH report --db results/gear-pair.sqlite --name gear-pair -p gear-pair --replace --title "The paper's gear pair (eq. 9): poly7 and the exact dead zone"

echo "reports: benchmarks (results/benchmarks)"
$PY benchmarks/gear_bench.py
$PY benchmarks/tolerance_bench.py
$PY benchmarks/brusselator_bench.py
$PY benchmarks/sweep_bench.py

echo "reports: the fault campaign (results/benchmarks/faults.md)"
$PY benchmarks/fault_campaign.py --seed 8
