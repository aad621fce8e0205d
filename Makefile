# Two promises on a fresh machine (Python 3.11 on PATH):
#   make demo   -- create .venv, install everything, run the main job on built-in defaults
#   make test   -- create .venv, install everything, run the test suite (the end-to-end
#                  runs marked slow are `make test-slow`; CI runs both)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-slow test-all bench paper paper-quick lint

# constraints.txt pins every package to the version the suite was last run with (Python
# 3.11), so that a fresh machine installs what was tested. The version file is a
# prerequisite too: the installed distribution's metadata carries the version, so a
# checkout that moves to another release reinstalls instead of reporting the old one.
$(STAMP): pyproject.toml constraints.txt negfb_control/_version.py
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet -c constraints.txt --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/negfb demo --out runs/demo

# The suite runs on TEST_JOBS cores (pytest-xdist; each test file on one worker, so that a
# file's shared fixtures are built once). `make test` is the suite but its end-to-end runs
# (marked slow: whole runs in Drake, against the robot process and franky-sim, kill and
# resume, the paper catalogue) and the browser tests; `make test-slow` runs those, and CI
# (.ci/run) runs both. The browser tests run in a process of their own: after the rest of
# the suite in the same process, headless Chromium's screenshot hung past its timeout (seen
# twice in a fresh clone; alone they take about 20 s). The slow runs are handed out one at a
# time (--dist worksteal): most of their files hold one test of 15 to 95 s, and whole files
# on two workers left one idle for two minutes at the end (425 s of wall time for tests
# that take about 600 s in all).
TEST_JOBS ?= 2
test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m 'not slow and not browser' -n $(TEST_JOBS) --dist loadfile --durations=15

test-slow: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m 'slow and not browser' -n $(TEST_JOBS) --dist worksteal --durations=15
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m browser

test-all: test test-slow

bench: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_core --out docs/bench-core.json
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_scaling --out docs/bench-scaling.json --plot docs/scaling.png
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_franka --out docs/bench-franka.json
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_planners --out docs/bench-planners.json
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_sims --out docs/bench-sims.json
	MPLBACKEND=Agg $(BIN)/python -m benchmarks.bench_load --out docs/bench-load.json

# Every experiment of the paper into runs/paper (finished runs are reused), then its report
# and plots copied to docs/ (paper-report.md, figures/GROUP.png), as the README shows them.
paper: $(STAMP)
	MPLBACKEND=Agg $(BIN)/negfb experiment paper --out runs/paper --trials 50 --jobs 2 --resume
	mkdir -p docs/figures
	for png in runs/paper/*/success.png; do cp "$$png" "docs/figures/$$(basename "$$(dirname "$$png")").png"; done
	sed -E 's#\]\(([a-z_]+)/success\.png\)#](figures/\1.png)#' runs/paper/report.md > docs/paper-report.md

# The same groups with 10 trials (4 on the Franka): does the whole pipeline run?
paper-quick: $(STAMP)
	MPLBACKEND=Agg $(BIN)/negfb experiment paper --out runs/paper-quick --quick --jobs 2 --resume

# ruff's settings, pydocstyle (numpy convention) included, and mypy's are in pyproject.toml.
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
