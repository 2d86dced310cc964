# Every target creates .venv from the project's own files when it is missing or stale.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: run test lint bench clean venv engine

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) && $(PY) -c 'import sys' 2>/dev/null || $(PYTHON) -m venv --clear $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -c constraints.txt -e '.[dev,viz]'
	@touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(VENV)/bin/helipad up

# The suite in parallel processes (pytest-xdist), one test file per worker at a time: a
# file's module fixtures (a recorded landing, the link tests' flight) are made once. The
# integration landings run in real time and mostly wait, so two workers overlap them on
# two cores. TEST_WORKERS=0 runs everything in this process.
TEST_WORKERS ?= 2
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

lint: $(STAMP)
	$(VENV)/bin/ruff check helipad schemas services tests
	$(VENV)/bin/ruff format --check helipad schemas services tests
	$(VENV)/bin/mypy

# A Docker engine, compose v2 and the base image for docker-compose.yml (root; idempotent,
# about a second once done): what tests/integration/test_compose_up.py runs on.
engine:
	bash docker/dev-engine.sh

bench: $(STAMP)
	$(VENV)/bin/helipad bench all

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
