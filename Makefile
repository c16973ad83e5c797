# Two entry points: `make test` and `make demo`. Both create or reuse .venv from
# pyproject.toml, so a fresh clone needs nothing but python3 (>= 3.11).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
MAVPROXY_VERSION := 1.8.75
# `make test` runs pytest twice (tests/conftest.py says why, docs/test-times.md what it
# measured): the tests marked `alone` in one process, then the rest on TEST_WORKERS
# pytest-xdist workers in two lanes. Both always run; the target fails if either did.
# PYTEST_ARGS adds options to both (--durations=80).
TEST_WORKERS ?= 2

.PHONY: test demo bench results lint clean-venv

$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	$(PY) -m pip install --quiet --no-deps mavproxy==$(MAVPROXY_VERSION)
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -m alone $(PYTEST_ARGS); alone=$$?; \
	$(PY) -m pytest -m 'not alone' -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder \
	    $(PYTEST_ARGS); rest=$$?; \
	echo "make test: alone exit $$alone, the rest exit $$rest"; \
	test $$alone -eq 0 && test $$rest -eq 0

results: $(STAMP)
	$(PY) tools/make_results.py

lint: $(STAMP)
	$(PY) -m ruff check .

demo: $(STAMP)
	$(PY) tools/demo.py

# Every bench/bench_*.py, their output written to docs/benchmarks.md (bench/report.py);
# RotorPy and Dask are bench-only dependencies (pyproject's "bench" extra).
BENCH_STAMP := $(VENV)/.bench-stamp
$(BENCH_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	touch $(BENCH_STAMP)

bench: $(BENCH_STAMP)
	$(PY) -m bench.report

clean-venv:
	rm -rf $(VENV)
