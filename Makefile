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

# Hours of machine operation in one process with faults injected: resident memory flat, step
# time in the first and last hour, fault and fallback counts, the onboard BMS's SoC error (the
# fuzzy observer on the LMN pack, never reset; results/bench/soak.json). Not part
# of `make bench` or `make test`; SOAK_HOURS=1 make soak for a shorter run.
SOAK_HOURS ?= 8
.PHONY: soak
soak: $(STAMP)
	$(BIN)/python benchmarks/soak.py --hours $(SOAK_HOURS)

# Experiments in dependency order; each stage is cached by its configuration and the code
# version (experiments/_cache.py), so a rerun resumes and recomputes only what went stale.
# exp-soc and exp-doe use the cell models of exp-lmn.
EXPERIMENTS := exp-conventional exp-master exp-master-varied exp-economic exp-economic-repeated \
	exp-baselines exp-slave exp-slave-tuning exp-cycle-detection exp-engine exp-bms exp-contraction \
	exp-stability exp-optimum exp-lab exp-lmn exp-soc exp-doe exp-reliability
.PHONY: docs readme $(EXPERIMENTS)

experiments: $(EXPERIMENTS)
	$(MAKE) readme

exp-conventional exp-master exp-economic exp-economic-repeated exp-baselines exp-slave \
	exp-slave-tuning exp-cycle-detection exp-engine exp-bms exp-contraction exp-stability \
	exp-optimum exp-lab exp-lmn exp-reliability: $(STAMP)
	$(BIN)/python experiments/$(subst -,_,$@).py

exp-master-varied: $(STAMP)
	$(BIN)/python experiments/exp_master.py --variation varied

exp-soc exp-doe: exp-lmn
	$(BIN)/python experiments/$(subst -,_,$@).py

# The README's headline table, generated from the results (between its headline markers).
readme: $(STAMP)
	$(BIN)/python tools/update_readme.py

DOCS_STAMP := $(VENV)/.docs-installed
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e '.[dev,docs]'
	touch $(DOCS_STAMP)

# The documentation site, built offline into site/; warnings are errors.
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks experiments tools
	$(BIN)/ruff format --check src tests benchmarks experiments tools
	$(BIN)/mypy

format: $(STAMP)
	$(BIN)/ruff format src tests benchmarks experiments tools
	$(BIN)/ruff check --fix src tests benchmarks experiments tools

clean:
	rm -rf $(VENV) build site *.egg-info src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
