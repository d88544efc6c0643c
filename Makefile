# ackermann: the two commands of the README quick start are `make demo` and `make test`.
# Both create .venv (with the Python on PATH) and install into it when needed.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin

.PHONY: help demo test test-fast lint format bench pictures clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e .
	@touch $@

# The dev extras include training's (PyTorch, ONNX). From the public index PyTorch resolves to
# a CUDA build of several GB; `make test TORCH_INDEX=URL` takes it from URL first, e.g.
# PyTorch's own CPU-only wheel index (README: Installing).
TORCH_INDEX ?=

$(VENV)/.installed-dev: pyproject.toml | $(BIN)/python
	$(if $(TORCH_INDEX),$(BIN)/python -m pip install -q torch==2.13.0 --index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install -q -e '.[dev]'
	@touch $@

$(VENV)/.installed-bench: pyproject.toml | $(BIN)/python
	$(BIN)/python -m pip install -q -e '.[dev,bench]'
	@touch $@

demo: $(VENV)/.installed  ## set up and run the default simulation (results/simulate/<timestamp>/)
	$(BIN)/ackermann simulate

test: $(VENV)/.installed-dev  ## set up and run the whole test suite (on every core)
	$(BIN)/python -m pytest -n auto

test-fast: $(VENV)/.installed-dev  ## the suite without the slow end-to-end tests
	$(BIN)/python -m pytest -n auto -m "not slow"

lint: $(VENV)/.installed-dev  ## ruff lint and format check, mypy
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy  # core/, conf/ and cli/ as ackermann.core, .conf, .cli (pyproject.toml)

format: $(VENV)/.installed-dev  ## apply ruff's formatting and import order
	$(BIN)/ruff check --fix .
	$(BIN)/ruff format .

bench: $(VENV)/.installed-bench  ## plant throughput vs CommonRoad; closed-loop run and command time
	$(BIN)/python benchmarks/bench_plant.py
	$(BIN)/python benchmarks/bench_closed_loop.py
	$(BIN)/python benchmarks/bench_sweep.py

pictures: $(VENV)/.installed  ## regenerate the README's pictures (docs/img/) from the shipped configs
	$(BIN)/python docs/make_pictures.py

clean:  ## remove the virtual environment and caches (results/ is kept)
	rm -rf $(VENV) .pytest_cache .ruff_cache .mypy_cache .hypothesis
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
