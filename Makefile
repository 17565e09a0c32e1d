# One-command set-up and jobs. `make train` and `make test` create .venv themselves.
# `make train ARGS="--resume"` passes options to the command (python -m sb3_hybrid_ddpg train --help).
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The CPU build of torch first: a plain "torch" requirement would pull a multi-GB CUDA build.
TORCH ?= torch==2.13.0
# Test processes (pytest-xdist), each on one torch thread: the 2 cores of the CI machine.
TEST_WORKERS ?= 2

.PHONY: install train test test-wheel test-sb3 test-slow lint docs bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q $(TORCH)
	$(PY) -m pip install -q -e ".[extra,tune,zoo,bench,postgres,sbx,dev]"
	touch $@

install: $(VENV)/.installed

train: install
	$(PY) -m sb3_hybrid_ddpg train $(ARGS)

# The wheel's test included: it starts first (tests/conftest.py) and installs beside the rest.
test: install lint docs
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup -m 'not slow' --durations=15

# The wheel as users get it: built, installed into a fresh venv with the core alone, then the extras.
test-wheel: install
	$(PY) -m pytest -q -m wheel -s tests/test_wheel.py

# SB3's own tests/test_buffers.py and tests/test_her.py with the prioritized classes swapped in (part of make test).
test-sb3: install
	$(PY) -m pytest -q tests/test_sb3_suites.py

test-slow: install
	$(PY) -m pytest -q -m slow

lint: install
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

docs: install
	$(VENV)/bin/mkdocs build --strict --quiet --site-dir site

bench: install
	$(PY) -m benchmarks.measure env_throughput
	$(PY) -m benchmarks.measure buffer_throughput

clean:
	rm -rf $(VENV) site build dist *.egg-info
