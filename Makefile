# One interface for developers and CI: make demo, make test, make lint, make bench.
VENV ?= .venv
PY := $(VENV)/bin/python
PIP := $(VENV)/bin/pip
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# torch, installed before the package so that no other build is pulled in; where the index is
# PyPI, TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu" takes the CPU build
TORCH ?= torch==2.13.0

export OMP_NUM_THREADS ?= 1
export MKL_NUM_THREADS ?= 1

.PHONY: install demo test test-slow lint format type bench clean docs docs-serve results-page

PYTHON ?= python3

$(PY):
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(PY) pyproject.toml
	$(PIP) install --quiet --upgrade pip
	$(PIP) install --quiet $(TORCH)
	$(PIP) install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

DEMO := .demo
DEMO_ENV := MINARI_DATASETS_PATH=$(DEMO)/datasets

# The main job end to end on a small default: teachers, a dataset, ADV-CQL, its evaluation
# and its learning curve.
demo: install
	rm -rf $(DEMO)
	$(BIN)/droneoffline teacher check --task all --episodes 5
	$(DEMO_ENV) $(BIN)/droneoffline collect --task hover --episodes 20
	$(DEMO_ENV) $(BIN)/droneoffline train --algo adv-cql --dataset local/hover-expert-v0 --steps 300 \
		--eval-every 100 --out $(DEMO)/runs/hover-adv-cql
	$(DEMO_ENV) $(BIN)/droneoffline evaluate $(DEMO)/runs/hover-adv-cql --episodes 10
	$(BIN)/droneoffline plot $(DEMO)/runs --out $(DEMO)/plots

# the default tests in two worker processes, one a core here (TEST_WORKERS=0: all in this
# process; tests of one xdist_group share a worker); the slow ones keep to one process: they
# include the speed targets, which must not share a core
TEST_WORKERS ?= 2

test: install
	$(BIN)/pytest -q -n $(TEST_WORKERS) --dist loadgroup

test-slow: install
	$(BIN)/pytest -q -m slow

lint: install
	$(BIN)/ruff check droneoffline tests
	$(BIN)/ruff format --check droneoffline tests
	$(BIN)/mypy
	$(BIN)/lint-imports

format: install
	$(BIN)/ruff format droneoffline tests
	$(BIN)/ruff check --fix droneoffline tests

type: install
	$(BIN)/mypy
	$(BIN)/lint-imports

bench: install
	$(BIN)/droneoffline bench env --task hover
	$(BIN)/droneoffline bench collect --task hover

# The results page of the docs, made from the runs committed under benchmarks/cpu alone
# (their final models' 20-episode evaluations), and the README's summary table; run it after
# new runs land; it opens with the coverage of the reference table that benchmarks/table.toml
# plans, after a section for the long preset (benchmarks/long, planned by
# benchmarks/table-long.toml, its runs left estimated from the budget study's). It also gathers BC, 10%-BC and the gap reports (benchmarks/gap) into the
# measured section of every dataset card (datasets/measured.json), and draws a transfer
# figure from each of benchmarks/transfer and benchmarks/transfer-* (kept `droneoffline
# transfer` runs: HoverDownfall, and the scenario studies) that exists.
results-page: install
	$(BIN)/droneoffline report benchmarks/cpu --out docs/results.md --wide --evaluation 20 --summary-into README.md --cards-into datasets --gaps benchmarks/gap --notes-into docs/notes --budget benchmarks/budget \
		--table benchmarks/table.toml --preset-section benchmarks/long:benchmarks/table-long.toml $(foreach d,$(wildcard benchmarks/transfer benchmarks/transfer-*),--transfer $(d)) \
		$(foreach d,$(wildcard benchmarks/scenarios),--robustness $(d))

DOCS_STAMP := $(VENV)/.installed-docs
# MkDocs 1.6 plugins print a notice about a future MkDocs 2 on every build; it says nothing about this site.
DOCS_ENV := NO_MKDOCS_2_WARNING=1 DISABLE_MKDOCS_2_WARNING=true

$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(PIP) install --quiet -e ".[docs]"
	touch $(DOCS_STAMP)

# The documentation site into site/, warnings as errors; GIFs are cached in docs/.cache/
# (DRONEOFFLINE_DOCS_GIFS=tasks or none renders fewer).
docs: $(DOCS_STAMP)
	$(DOCS_ENV) $(BIN)/mkdocs build --strict

docs-serve: $(DOCS_STAMP)
	$(DOCS_ENV) $(BIN)/mkdocs serve

clean:
	rm -rf $(VENV) $(DEMO) build *.egg-info .pytest_cache .ruff_cache .mypy_cache site docs/.cache
