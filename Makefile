# Set-up and main jobs. `make demo` and `make test` work on a fresh machine.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: venv headers toolchains demo test bench fmus native docs clean

venv: $(STAMP)

# setup.py and the C of the package (the master loop, the run files' records, the YAML
# helpers): the editable install compiles them, so a change to any must reinstall (a
# library of another ABI is refused at run time).
# pip prints what it collects and installs (minutes on a fresh machine); the filter hides
# setuptools' "Editable installation" notice, which every editable install of a package
# that maps folders (setup.py: the adapters as package data) prints and which asks nothing.
$(STAMP): pyproject.toml setup.py src/taylor_npc/cosim/kernel.c src/taylor_npc/archive/messages.c $(wildcard src/taylor_npc/common/libyaml_*) | headers
	@echo "creating $(VENV) and installing the package with its dev tools (a few minutes the first time)"
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	PYTHONWARNINGS="ignore:Editable installation:UserWarning" $(PY) -m pip install -e ".[dev]"
	touch $(STAMP)

# Builds the FMUs (only those whose sources changed: build/fmus keeps each FMU's content
# key, build/fmu-cache the FMUs by key), runs every study in studies/ into
# results/<study>/ (the core presets when there is none; finished runs are kept) and
# writes results/report.md with the figures. A second `make demo` builds and runs nothing.
DEMO_OUT ?= results
DEMO_STUDIES ?= studies
demo: venv
	$(PY) build_fmu.py
	$(VENV)/bin/taylor-npc demo --out $(DEMO_OUT) --studies $(DEMO_STUDIES)

# Debian packages the tests need beyond Python: the C cross-compiler for the native FMUs'
# win64 binaries (binaries/win64/<id>.dll), and oneTBB's runtime, which ecospy's bundled
# libecosc.so links against (libtbb.so.12; ecos is the third co-simulation master of
# tests/cosim/test_ssp_ecos.py). Each is installed with apt-get when missing (CI runs as
# root on Debian) and left alone when present. Elsewhere it says what to install, and the
# tests that need it skip with that reason.
# libyaml's header, for the YAML helpers in C (src/taylor_npc/common/libyaml_*.c, an
# optional extension: without the header the package installs without it, and study
# files are read at the speed of PyYAML's CParser events). Installed like the toolchains.
YAML_H := /usr/include/yaml.h
YAML_PKG := libyaml-dev
headers:
	@if [ -f $(YAML_H) ]; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing $(YAML_PKG) (libyaml's header, for the YAML helpers in C)"; \
		{ $(APT_GET) update -qq && \
		  $(APT_GET) install -y -qq --no-install-recommends $(YAML_PKG) >/dev/null; } || \
		echo "make headers: apt-get install $(YAML_PKG) failed: study files are read" \
			"without the YAML helpers in C (slower)"; \
	else \
		echo "make headers: $(YAML_H) not found and cannot apt-get install $(YAML_PKG)" \
			"(not root or no apt-get): study files are read without the YAML helpers in C (slower)"; \
	fi

MINGW_CC := x86_64-w64-mingw32-gcc
MINGW_PKG := gcc-mingw-w64-x86-64
TBB_LIB := libtbb.so.12
TBB_PKG := libtbb12
APT_GET := DEBIAN_FRONTEND=noninteractive apt-get

toolchains:
	@if command -v $(MINGW_CC) >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing $(MINGW_PKG) (for the win64 binaries of the native FMUs)"; \
		$(APT_GET) update -qq && \
		$(APT_GET) install -y -qq --no-install-recommends $(MINGW_PKG) >/dev/null && \
		command -v $(MINGW_CC) >/dev/null; \
	else \
		echo "make toolchains: $(MINGW_CC) not found and cannot apt-get install $(MINGW_PKG)" \
			"(not root or no apt-get): the native FMUs get no win64 binary and its tests skip"; \
	fi
	@if /sbin/ldconfig -p 2>/dev/null | grep -q '$(TBB_LIB)'; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "installing $(TBB_PKG) (oneTBB's runtime, for ecospy's libecosc.so)"; \
		$(APT_GET) update -qq && \
		$(APT_GET) install -y -qq --no-install-recommends $(TBB_PKG) >/dev/null && \
		/sbin/ldconfig -p | grep -q '$(TBB_LIB)'; \
	else \
		echo "make toolchains: $(TBB_LIB) not found and cannot apt-get install $(TBB_PKG)" \
			"(not root or no apt-get): ecospy cannot load and the ecos tests skip"; \
	fi

# The import-linter contracts of pyproject.toml (the package's layers), the API reference
# built with warnings as errors (into a temporary folder, removed after), then the whole
# suite, slow tests included, on two pytest-xdist workers (`--dist loadgroup`: the tests
# of an `xdist_group` share one worker and its module fixtures; the FMUs come from the
# build cache, built once for both workers). A developer's fast set: pytest -m "not slow".
TEST_WORKERS ?= 2
test: venv toolchains
	$(VENV)/bin/lint-imports
	site=$$(mktemp -d) && $(MAKE) --no-print-directory docs SITE=$$site; \
	  status=$$?; rm -rf "$$site"; exit $$status
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

# The documentation site (docs/, the API reference from the docstrings) into $(SITE).
SITE ?= site
docs: venv
	$(VENV)/bin/mkdocs build --strict --quiet --site-dir $(SITE)

# Every benchmark, each in its own interpreter; fails if one fails (docs/performance.md).
bench: venv
	$(PY) benchmarks/run.py

fmus: venv
	$(PY) build_fmu.py

# The native C twins (source-code FMUs with a linux64 binary, and win64 once
# `make toolchains` has installed mingw-w64) into build/fmus/native/.
native: venv toolchains
	$(PY) build_fmu.py --native

clean:
	rm -rf build results site
