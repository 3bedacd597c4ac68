# Plain set-up: the first `make demo` or `make test` creates .venv and installs the project.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test unit e2e bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/trustpatrol demo

# The whole suite: everything in one process (unit, golden, figures), then the e2e tests (real processes over
# Zenoh on loopback; a few minutes).
test: $(STAMP)
	$(PY) -m pytest -q -m "not e2e"
	$(PY) -m pytest -q -m e2e

# The quick inner loop: no process, no Zenoh session, no whole-run goldens or figures (marks e2e and slow).
unit: $(STAMP)
	$(PY) -m pytest -q -m "not e2e and not slow"

# Only the tests that start processes or open Zenoh sessions.
e2e: $(STAMP)
	$(PY) -m pytest -q -m e2e

bench: $(STAMP)
	$(PY) -m bench.benchmark --out bench.json
	$(PY) -m bench.startup --out bench_startup.json

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache
