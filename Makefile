# Plain set-up: the first `make demo` or `make test` creates .venv and installs the project.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test unit e2e bench compiled compiled-check pure clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/trustpatrol demo

# Parallel workers of pytest-xdist for the whole suite and the e2e tests. Tests that share a module fixture stay
# in one worker; the e2e tests are queued first (they mostly wait on the sim clock), the in-process tests fill in
# (tests/conftest.py). Two workers on 2 cores: two real-process runs at once (10 processes each, about 0.65 of a
# core at 150x) leave the runs room to keep their time scale; a third at once would saturate the cores and
# make the timing claims (crosscheck, liar, running max) depend on the scheduler. JOBS=1: one process, in order.
JOBS ?= 2
XDIST = $(if $(filter 1,$(JOBS)),,-n $(JOBS) --dist loadgroup --no-loadscope-reorder)

# The whole suite: unit, golden, figures and the e2e tests (real processes over Zenoh on loopback), in one run.
test: $(STAMP)
	$(PY) -m pytest -q $(XDIST)

# The quick inner loop: no process, no Zenoh session, no whole-run goldens or figures (marks e2e and slow).
unit: $(STAMP)
	$(PY) -m pytest -q -m "not e2e and not slow"

# Only the tests that start processes or open Zenoh sessions.
e2e: $(STAMP)
	$(PY) -m pytest -q -m e2e $(XDIST)

bench: $(STAMP)
	$(PY) -m bench.benchmark --out bench.json
	$(PY) -m bench.startup --out bench_startup.json

# The optional compiled build (docs/compiled.md): mypyc compiles the in-process run's hot pure modules
# (trustpatrol/_native.py) into extensions beside their sources, in this checkout. Needs a C compiler; `make pure`
# removes it. A source changed since the build runs as Python (with a warning) until `make compiled` again.
BUILD_TOOLS := 'mypy==2.5.0' 'setuptools>=77' wheel
compiled: $(STAMP)
	$(PY) -m pip install --quiet $(BUILD_TOOLS)
	TRUSTPATROL_COMPILE=1 $(PY) setup.py --quiet build_ext --inplace
	$(PY) -c "from trustpatrol import _native; print('trustpatrol build:', _native.state())"

# CI's check of the compiled build: the goldens (bit for bit) and the in-process tests, run compiled.
compiled-check: compiled
	$(PY) -m tests.golden.record --check
	$(PY) -m pytest -q -m "not e2e" $(XDIST)

pure:
	find trustpatrol agents authority common deploy experiments -name '*.so' -delete
	rm -f trustpatrol/_compiled_sources.json

clean: pure
	rm -rf $(VENV) build *.egg-info .pytest_cache
