# Front door. `make` sets up ./.venv and runs the main job; `make test` sets up and runs the tests.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: all setup main test test-fast bench study report analysis robust clean

all: main

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# The main job: the paper's gains evaluated (fidelity, step convergence), the study (resumed: finished
# runs are not recomputed) and report/report.pdf. QUICK=1 runs the small CI version of the study.
main: setup
	$(PY) -m toolkit fidelity
	$(PY) -m toolkit convergence
	$(PY) studies/robust.py --report-only
	$(MAKE) -C report study all PYTHON=$(abspath $(PY)) $(if $(QUICK),QUICK=1)

study: setup
	$(MAKE) -C report study PYTHON=$(abspath $(PY)) $(if $(QUICK),QUICK=1)

report: setup
	$(PY) studies/robust.py --report-only
	$(MAKE) -C report all PYTHON=$(abspath $(PY)) $(if $(QUICK),QUICK=1)

# Beyond the paper: 30-run statistics, baselines, stability and robustness (a longer study), then
# the report with its analysis section (QUICK=1: the quick analysis, and the quick paper study if
# the report has none yet).
analysis: setup
	$(PY) studies/analysis.py $(if $(QUICK),--quick)
	$(MAKE) -C report all PYTHON=$(abspath $(PY)) $(if $(QUICK),QUICK=1)

# Robust tuning (a nominal and a robust controller per plant, validated on held-out models; longer than
# `make`), then the report with its section (QUICK=1: the quick study, WB only). `make` and `make report`
# render the section from whichever robust store exists (the full one if finished, else the quick one;
# the section says which) without computing anything.
robust: setup
	$(PY) studies/robust.py $(if $(QUICK),--quick)
	$(MAKE) -C report all PYTHON=$(abspath $(PY)) $(if $(QUICK),QUICK=1)

test: setup
	$(PY) -m pytest tests

# The fast tier: every test but those marked `slow` (they run a study, a subprocess or a cluster).
test-fast: setup
	$(PY) -m pytest -m "not slow" tests

bench: setup
	$(PY) -m toolkit bench

# The documentation site (docs/, Sphinx): the `docs` extra installed once into ./.venv, then
# docs/_build/html/index.html, every warning an error.
.PHONY: docs
DOCS_STAMP := $(VENV)/.installed-docs

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	$(VENV)/bin/sphinx-build -W --keep-going -b html docs docs/_build/html

clean:
	rm -rf $(VENV) build *.egg-info docs/_build docs/api.rst
