# Two promises on a fresh machine (Python 3.11 on PATH):
#   make demo   -- create .venv, install everything, run the main job on built-in defaults
#   make test   -- create .venv, install everything, run the test suite (fast and slow)
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-fast bench lint

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/negfb demo --out runs/demo

# The browser test runs in a process of its own: after the rest of the suite in the same
# process, headless Chromium's screenshot hung past its timeout (seen twice in a fresh
# clone; alone it takes about 20 s).
test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m 'not browser'
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m browser

test-fast: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -m 'not slow'

bench: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m negfb_control.bench --out docs/bench-core.json
	MPLBACKEND=Agg $(BIN)/python -m negfb_control.bench_scaling --out docs/bench-scaling.json --plot docs/scaling.png
	MPLBACKEND=Agg $(BIN)/python -m models.bench_franka --out docs/bench-franka.json
	MPLBACKEND=Agg $(BIN)/python -m planners.bench_planners --out docs/bench-planners.json
	MPLBACKEND=Agg $(BIN)/python -m sims.bench_sims --out docs/bench-sims.json

lint: $(STAMP)
	$(BIN)/ruff check .
