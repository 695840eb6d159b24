# nrmm: every target works on a fresh clone; the first one creates .venv and installs the project.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench experiments lint format clean

# One BLAS thread: on this 2-core class of machine a threaded BLAS spins against the other work
# (measured: it roughly triples LOLIMOT's wall time). Override with OPENBLAS_NUM_THREADS=2 make ...
export OPENBLAS_NUM_THREADS ?= 1

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/nrmm demo --out results/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

# Everything but the tests marked slow (PyBaMM runs, full reference-cycle closed loops, the CLI
# end to end): the lane to run while developing; `make test` runs all.
.PHONY: test-fast
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not slow"

bench: $(STAMP)
	$(BIN)/python tools/run_scripts.py benchmarks 'bench_*.py'

experiments: $(STAMP)
	$(BIN)/python tools/run_scripts.py experiments 'exp_*.py'

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks experiments tools
	$(BIN)/ruff format --check src tests benchmarks experiments tools
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format src tests benchmarks experiments tools
	$(BIN)/ruff check --fix src tests benchmarks experiments tools

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
