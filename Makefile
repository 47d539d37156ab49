# Two commands on a fresh machine: `make demo` and `make test`. Each sets up .venv itself.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python

.PHONY: demo test lint bench clean

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(VENV)/.stamp-base: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install --quiet -e .
	touch $@

$(VENV)/.stamp-test: pyproject.toml | $(VENV)/bin/python
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@ $(VENV)/.stamp-base

demo: $(VENV)/.stamp-base
	$(VENV)/bin/foamt1 demo -o reports

test: $(VENV)/.stamp-test
	$(PY) -m ruff check .
	$(PY) -m pytest -q -n 2

lint: $(VENV)/.stamp-test
	$(PY) -m ruff check .

bench: $(VENV)/.stamp-test
	$(PY) benchmarks/run_all.py

clean:
	rm -rf $(VENV) .pytest_cache
