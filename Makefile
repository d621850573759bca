# Developer tasks. `make test` is what CI runs (.ci/run).

VENV := .venv
PY := $(VENV)/bin/python
PYTEST_ARGS ?=

# Prints the command for a Python 3.12: python3.12 if it runs, else pyenv's 3.12.
FIND_PYTHON := if python3.12 --version >/dev/null 2>&1; then echo python3.12; \
	else echo "env PYENV_VERSION=3.12 python3.12"; fi

.PHONY: venv demo lint test test-slow bench clean

venv: $(VENV)/.installed

$(PY):
	$$($(FIND_PYTHON)) -m venv $(VENV)

# Reinstall whenever pyproject.toml or this file changes. Meta-World comes after, without its dependencies: it declares
# mujoco==3.3.0 but runs on mpil's MuJoCo 4 (README), and its other dependencies are mpil's.
METAWORLD := metaworld==3.1.2
$(VENV)/.installed: pyproject.toml Makefile | $(PY)
	$(VENV)/bin/pip install -e ".[dev]"
	$(VENV)/bin/pip install --no-deps "$(METAWORLD)"
	touch $@

demo: venv
	$(VENV)/bin/mpil demo --out runs/demo

lint: venv
	$(VENV)/bin/ruff check mpil cli tests
	$(VENV)/bin/lint-imports
	$(VENV)/bin/mypy

test: lint
	$(PY) -m pytest $(PYTEST_ARGS)

test-slow: venv
	$(PY) -m pytest -m slow $(PYTEST_ARGS)

bench: venv
	$(VENV)/bin/mpil bench mp --out runs/bench/mp.json

# Removes generated outputs; keeps .venv and built datasets.
clean:
	rm -rf runs build dist *.egg-info .pytest_cache
	find . -path ./.venv -prune -o -type d -name __pycache__ -exec rm -rf {} +
