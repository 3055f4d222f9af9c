# Developer tasks. Needs only python3 (with venv and pip) and GNU make; everything else is
# installed into .venv from pyproject.toml. Run `make help` for the list of targets.

SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
# Reinstall whenever pyproject.toml or constraints.txt is newer than the stamp (edited, or changed
# by a checkout). constraints.txt pins every version a fresh install gets (the newest that pass).
STAMP := $(VENV)/.installed
CONSTRAINTS := constraints.txt
EXTRAS := test,notebooks,fast,netcdf

LINT_PATHS := $(wildcard flatlab tests benchmarks)
NOTEBOOKS := $(sort $(wildcard notebooks/*.ipynb))
PYTEST := $(PY) -m pytest -p no:cacheprovider
NBVAL := --nbval --nbval-current-env --nbval-sanitize-with .nbval_sanitize.cfg
# pytest-xdist workers for make test: one per core by default; WORKERS=0 runs in one process.
# nbval needs --dist loadscope: a notebook's cells share one kernel, so one worker runs them all.
WORKERS ?= auto
XDIST := $(if $(filter 0,$(WORKERS)),,-n $(WORKERS))

.DEFAULT_GOAL := help
.PHONY: help venv test test-latest constraints lint format report clean browser

help:
	@echo "make venv     create .venv and install flatlab with the test, notebook, fast, netcdf and mujoco extras"
	@echo "make test     ruff, the unit tests and nbval on notebooks/*.ipynb (what .ci/run runs)"
	@echo "make report   execute every notebook and render HTML into reports/ (works offline)"
	@echo "make lab      open the notebooks in JupyterLab (from .venv)"
	@echo "make test-latest  the same tests against the newest releases (.venv-latest, no pins)"
	@echo "make constraints  rewrite constraints.txt from .venv (after make test passed)"
	@echo "make lint     ruff check and ruff format --check"
	@echo "make format   ruff format and ruff check --fix"
	@echo "make clean    remove generated HTML and caches (keeps .venv)"

$(PY):
	$(PYTHON) -m venv $(VENV) || { echo "could not create $(VENV): install the venv module (e.g. apt-get install python3-venv)" >&2; exit 1; }

$(STAMP): pyproject.toml $(CONSTRAINTS) | $(PY)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -c $(CONSTRAINTS) -e '.[$(EXTRAS)]'
	$(PY) -m pip install -c $(CONSTRAINTS) -e '.[mujoco]' || echo "could not install the mujoco extra: its tests and notebook 15 will be skipped or fail" >&2
	# byte-code written once: an editable install writes none, and where PYTHONDONTWRITEBYTECODE is set
	# every command would compile flatlab's modules again (0.4-0.6 s of each start-up)
	$(PY) -m compileall -q flatlab
	touch $@

venv: $(STAMP)

# The unit tests run with the non-interactive Agg backend. The notebook kernels get the inline
# backend instead: under Agg, figures would vanish from the outputs nbval compares.
test: $(STAMP) browser
	$(PY) -m ruff check $(LINT_PATHS)
	MPLBACKEND=Agg $(PYTEST) $(XDIST) tests
ifneq ($(NOTEBOOKS),)
	MPLBACKEND=module://matplotlib_inline.backend_inline $(PYTEST) $(XDIST) $(if $(XDIST),--dist loadscope) $(NBVAL) $(NOTEBOOKS)
else
	@echo "no notebooks/*.ipynb yet: nothing for nbval to check"
endif

# The newest releases, unpinned, in a venv of their own: what the next fresh install would get
# without constraints.txt. A failure here is a reason to fix flatlab before moving the pins.
test-latest: browser
	$(PYTHON) -m venv .venv-latest
	.venv-latest/bin/python -m pip install --upgrade pip
	.venv-latest/bin/python -m pip install --upgrade -e '.[$(EXTRAS),mujoco]'
	touch .venv-latest/.installed
	$(MAKE) VENV=.venv-latest test

constraints: $(STAMP)
	{ sed -n '1,3p' $(CONSTRAINTS); $(PY) -m pip freeze --exclude-editable; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)

# Headless Chromium for the offline-report test (tests/test_report_browser.py). Installed from
# the OS packages when missing and possible; otherwise that one test is skipped with a message.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing chromium for the browser test (apt-get)"; \
	    { apt-get install -y -qq chromium || { apt-get update -qq && apt-get install -y -qq chromium; }; } \
	      >/dev/null 2>&1 || echo "could not install chromium: the browser test will be skipped"; \
	  else echo "chromium missing (and not root): the browser test will be skipped"; fi; }

report: $(STAMP)
	$(PY) -m flatlab.report --out reports

# JupyterLab from .venv on notebooks/ (the notebook extra installs it); Ctrl-C stops it.
.PHONY: lab
lab: $(STAMP)
	$(VENV)/bin/jupyter lab notebooks/

lint: $(STAMP)
	$(PY) -m ruff check $(LINT_PATHS)
	$(PY) -m ruff format --check $(LINT_PATHS)

format: $(STAMP)
	$(PY) -m ruff format $(LINT_PATHS)
	$(PY) -m ruff check --fix $(LINT_PATHS)

clean:
	rm -f reports/*.html
	rm -rf .report-* .pytest_cache .ruff_cache .hypothesis build dist
	find . -path ./$(VENV) -prune -o \( -name __pycache__ -o -name .ipynb_checkpoints \) -type d -prune -exec rm -rf {} +
