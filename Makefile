# Set-up and main jobs. `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv demo test bench fmus native clean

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

# The import-linter contracts of pyproject.toml (the package's layers), then the suite.
test: venv
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q

bench: venv
	$(PY) benchmarks/run.py

fmus: venv
	$(PY) build_fmu.py

# The native C twins (source-code FMUs with a linux64 binary) into build/fmus/native/.
native: venv
	$(PY) build_fmu.py --native

clean:
	rm -rf build results
