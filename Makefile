# Set-up and main jobs. `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv demo test bench fmus docs clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# Builds the FMUs, runs every study in studies/ into results/<study>/ (the core presets
# when there is none) and writes results/report.md with the figures.
demo: venv
	$(PY) build_fmu.py
	$(VENV)/bin/taylor-npc demo --out results --studies studies

# The import-linter contracts of pyproject.toml (the package's layers), the API reference
# built with warnings as errors (into a temporary folder), then the suite.
test: venv
	$(VENV)/bin/lint-imports
	$(MAKE) --no-print-directory docs SITE=$$(mktemp -d)
	$(PY) -m pytest -q

# The documentation site (docs/, the API reference from the docstrings) into $(SITE).
SITE ?= site
docs: venv
	$(VENV)/bin/mkdocs build --strict --quiet --site-dir $(SITE)

# Every benchmark, each in its own interpreter; fails if one fails (docs/performance.md).
bench: venv
	$(PY) benchmarks/run.py

fmus: venv
	$(PY) build_fmu.py

clean:
	rm -rf build results site
