# Two entry points do all set-up on a fresh machine: `make demo` and `make test`. Both install the
# tested set of requirements/lock.txt (pip constraints over pyproject.toml's ranges); `make test-latest`
# runs the same checks on the newest releases those ranges allow, without the lock (docs/INSTALL.md).
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
LOCK := requirements/lock.txt
# Inside .venv: ignored by git and by the tests that walk the tree (tests/test_doc_links.py).
VENV_LATEST ?= .venv/latest
# torch's version has one place, the lock's torch== line. Where no CPU wheel of it is at hand (a local
# find-links folder), TORCH_PIP_ARGS='--extra-index-url https://download.pytorch.org/whl/cpu' takes the
# CPU build (2.13.0+cpu) rather than PyPI's CUDA one.
TORCH_VERSION := $(shell sed -n 's/^torch==\([^ ;#]*\).*/\1/p' $(LOCK))
TORCH_PIP_ARGS ?=

.PHONY: demo test lint typecheck imports check bench clean lock venv-latest test-latest

$(STAMP): pyproject.toml $(LOCK)
	@test -n "$(TORCH_VERSION)" || { echo "$(LOCK): no torch== line" >&2; exit 2; }
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c $(LOCK) --upgrade pip
	$(BIN)/pip install -q -c $(LOCK) $(TORCH_PIP_ARGS) torch==$(TORCH_VERSION)
	$(BIN)/pip install -q -c $(LOCK) -e '.[test,train,onnx]'
	$(BIN)/python requirements/update --check $(VENV)
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/occupancy demo

lint: $(STAMP)
	$(BIN)/ruff check models service clients bench tests
	$(BIN)/ruff format --check models service clients bench tests

typecheck: $(STAMP)
	$(BIN)/mypy

imports: $(STAMP)
	$(BIN)/lint-imports

check: lint typecheck imports

test: $(STAMP) check
	$(BIN)/python -m pytest -q

# Regenerate the lock from pyproject.toml in a throw-away venv (newest releases the ranges allow).
lock:
	$(PY) requirements/update

# A fresh venv with the newest releases pyproject.toml allows (torch stays the lock's version: it is
# installed first and then satisfies the range), then lint, typecheck and the suite on it.
venv-latest:
	rm -rf $(VENV_LATEST)
	$(PY) -m venv $(VENV_LATEST)
	$(VENV_LATEST)/bin/pip install -q --upgrade pip
	$(VENV_LATEST)/bin/pip install -q $(TORCH_PIP_ARGS) torch==$(TORCH_VERSION)
	$(VENV_LATEST)/bin/pip install -q -e '.[test,train,onnx]'
	@echo "releases that differ from $(LOCK):"
	@$(VENV_LATEST)/bin/python requirements/update --diff $(VENV_LATEST) | sed 's/^/  /'
	touch $(VENV_LATEST)/.installed

test-latest: venv-latest
	$(MAKE) VENV=$(VENV_LATEST) test

clean:
	rm -rf $(VENV) $(VENV_LATEST) .pytest_cache .mypy_cache .ruff_cache
