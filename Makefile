# The two commands of the README. Both do all the set-up on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test install install-base

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.base-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test]'
	touch $@

$(VENV)/.all-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test,ml,sparrow]'
	touch $(VENV)/.base-installed $@

install-base: $(VENV)/.base-installed
install: $(VENV)/.all-installed

# Main job on shipped data (no camera, no weights, no ../shared needed).
demo: install-base
	$(BIN)/traypack demo --out out/demo

test: install
	$(BIN)/pytest -q
