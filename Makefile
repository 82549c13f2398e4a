# Set-up, demo and tests. Needs only python3 (3.11) and make: uv is bootstrapped from PyPI into
# .uv/ and installs the pinned lock file into .venv/ (its cache hard-links packages, so a fresh
# clone sets up in seconds once the cache is warm).
PYTHON ?= python3
UV_VERSION := 0.13.8
UV := .uv/bin/uv
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the collision referee of tests/referee, without its dependencies (see pyproject.toml's test extra)
REFEREE := commonroad-drivability-checker==2025.4.0

.PHONY: venv bytecode demo test test-slow lint format-check typecheck check bench lock clean

venv: $(STAMP)

$(UV):
	$(PYTHON) -m venv .uv
	.uv/bin/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)

# Bytecode is compiled at install (these machines set PYTHONDONTWRITEBYTECODE, so Python never
# writes it itself and every fresh process, each worker included, would recompile torch and the
# rest from source): --compile-bytecode for the site-packages, compileall for our own sources.
$(STAMP): $(UV) requirements.lock pyproject.toml Makefile
	test -x $(PY) || $(UV) venv --quiet --python $(PYTHON) $(VENV)
	$(UV) pip sync --quiet --compile-bytecode --python $(PY) requirements.lock
	$(UV) pip install --quiet --compile-bytecode --python $(PY) --no-deps -e .
	$(MAKE) --no-print-directory bytecode
	$(UV) pip install --quiet --compile-bytecode --python $(PY) --no-deps $(REFEREE)
	touch $(STAMP)

# (Re)compile the project's own sources (only files changed since the last run are rewritten).
bytecode:
	$(PY) -m compileall -q -j 0 src bench

# Re-resolve the pinned lock file from pyproject.toml (run after changing a dependency).
lock: $(UV)
	$(UV) pip compile --quiet --python-version 3.11 --extra test --extra bench --extra ray pyproject.toml -o requirements.lock

demo: venv
	$(VENV)/bin/safe-rmm reproduce --quick --out results/demo

test: venv bytecode
	$(PY) -m pytest

test-slow: venv bytecode
	$(PY) -m pytest -m slow

# ruff, and the layer order of DESIGN.md as import contracts ([tool.importlinter] in pyproject).
lint: venv
	$(PY) -m ruff check src tests bench tools
	$(VENV)/bin/lint-imports

format-check: venv
	$(PY) -m ruff format --check src tests bench tools

# mypy on the modules without numba kernels ([tool.mypy] in pyproject.toml says which and why).
typecheck: venv
	$(VENV)/bin/mypy

# What CI enforces, fastest first: the format, lint and import contracts, types, the tests.
check: format-check lint typecheck test

bench: venv
	$(PY) bench/sim.py --json results/bench/sim.json

clean:
	rm -rf $(VENV) .uv results
