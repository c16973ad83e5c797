# Two entry points: `make test` and `make demo`. Both create or reuse .venv from
# pyproject.toml, so a fresh clone needs nothing but python3 (>= 3.11).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
MAVPROXY_VERSION := 1.8.75
# pytest-xdist workers for `make test` (docs/test-times.md: how it was chosen);
# TEST_WORKERS=0 runs the suite in one process; PYTEST_ARGS adds options (--durations=80).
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
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder $(PYTEST_ARGS)

results: $(STAMP)
	$(PY) tools/make_results.py

lint: $(STAMP)
	$(PY) -m ruff check .

demo: $(STAMP)
	$(PY) tools/demo.py

bench: $(STAMP)
	for script in bench/bench_*.py; do name=$$(basename $$script .py); echo "== $$name"; \
	    $(PY) -m bench.$$name || exit 1; done

clean-venv:
	rm -rf $(VENV)
