# mvrender: `make demo` renders the bundled demo, `make test` runs the test suite.
# Both set everything up first (idempotent: a second run installs nothing).
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
LLVM_STAMP := $(VENV)/.llvm

.PHONY: setup demo test test-fast lint golden clean

setup: $(STAMP) $(LLVM_STAMP)

$(VENV)/bin/python:
	python3 -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip

$(STAMP): pyproject.toml | $(VENV)/bin/python
	$(VENV)/bin/pip install -q -e '.[test,ray]'
	touch $@

# drjit's LLVM backend needs libLLVM >= 16 (Debian 12 ships 15): install libllvm19 when missing.
$(LLVM_STAMP): | $(VENV)/bin/python
	@bash .ci/ensure-llvm
	touch $@

demo: setup
	$(PY) -m mvrender demo

lint: setup
	$(VENV)/bin/ruff check mvrender tests bench

test: setup lint
	$(VENV)/bin/pytest -q

test-fast: setup
	$(VENV)/bin/pytest -q -m "not slow"

golden: setup
	$(VENV)/bin/pytest -q tests/golden --regen-golden

clean:
	rm -rf out .pytest_cache
