# Set-up, demo and tests. Needs only python3 (3.11) and make: uv is bootstrapped from PyPI into
# .uv/ and installs the pinned lock file into .venv/ (its cache hard-links packages, so a fresh
# clone sets up in seconds once the cache is warm).
PYTHON ?= python3
UV_VERSION := 0.13.8
UV := .uv/bin/uv
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv demo test test-slow lint bench lock clean

venv: $(STAMP)

$(UV):
	$(PYTHON) -m venv .uv
	.uv/bin/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)

$(STAMP): $(UV) requirements.lock pyproject.toml
	test -x $(PY) || $(UV) venv --quiet --python $(PYTHON) $(VENV)
	$(UV) pip sync --quiet --python $(PY) requirements.lock
	$(UV) pip install --quiet --python $(PY) --no-deps -e .
	touch $(STAMP)

# Re-resolve the pinned lock file from pyproject.toml (run after changing a dependency).
lock: $(UV)
	$(UV) pip compile --quiet --python-version 3.11 --extra test --extra bench --extra ray pyproject.toml -o requirements.lock

demo: venv
	$(VENV)/bin/safe-rmm reproduce --quick --out results/demo

test: venv
	$(PY) -m pytest

test-slow: venv
	$(PY) -m pytest -m slow

lint: venv
	$(PY) -m ruff check src tests bench

bench: venv
	$(PY) bench/sim.py --json results/bench/sim.json

clean:
	rm -rf $(VENV) .uv results
