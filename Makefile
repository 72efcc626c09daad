# Two entry points: `make demo` runs a full retrieval episode, `make test` runs the tests.
# Both create .venv with a Python >= 3.12 interpreter found on this machine and install the project.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

# First Python >= 3.12 found: plain commands on PATH, then pyenv's installs (pyenv shims on
# PATH fail for versions that are not selected, so they are tried last and checked by running).
FIND_PYTHON := for c in python3.12 python3.13 python3.14 python3 $$(ls -d $$HOME/.pyenv/versions/3.1[2-9]*/bin/python3 2>/dev/null); do \
    if "$$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then echo "$$c"; break; fi; done

DEMO_OUT ?= runs/demo

.PHONY: demo test lint install system-deps clean

system-deps:
	@# open3d needs libusb-1.0 at import time.
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	    echo "installing libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	fi
	@# The replay's browser test (tests/diagrams/test_replay_browser.py) opens recording.html in
	@# Debian's headless chromium.
	@if ! command -v chromium >/dev/null 2>&1; then \
	    echo "installing chromium (for the replay's browser test)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; \
	fi

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory system-deps
	@py="$$($(FIND_PYTHON))"; \
	if [ -z "$$py" ]; then echo "error: no Python >= 3.12 found (tried python3.12, python3.13, python3, ~/.pyenv/versions/3.1x)" >&2; exit 1; fi; \
	if [ ! -x $(PY) ]; then echo "creating $(VENV) with $$py"; "$$py" -m venv $(VENV); fi
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) scripts/run_episode.py --scenario models/scenarios/hierarchical_line.yaml --planner nbo --out $(DEMO_OUT)

test: $(STAMP)
	$(PY) -m pytest -q

# The linter, the formatter's check and the type checker (systems/ and truth/). The type checker
# reads the package through a tree of links named as it installs (pile_retrieval/systems ->
# systems/), since the editable install maps the names at import time only.
TYPECHECK := build/typecheck
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	@mkdir -p $(TYPECHECK)/pile_retrieval
	@for room in systems truth diagrams evaluation models cli; do ln -sfn ../../../$$room $(TYPECHECK)/pile_retrieval/$$room; done
	cd $(TYPECHECK) && ../../$(VENV)/bin/mypy --config-file ../../pyproject.toml -p pile_retrieval.systems -p pile_retrieval.truth

clean:
	rm -rf $(VENV) build *.egg-info
