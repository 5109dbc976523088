# The README's two commands: `make demo` and `make test`. Each sets up from nothing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# small numpy products must not spin OpenBLAS threads on a 2-core machine
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test test-all lint bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): pyproject.toml | $(BIN)/python
	@command -v openssl >/dev/null || (apt-get update -qq && apt-get install -y -qq openssl)
	@command -v tmux >/dev/null || (apt-get update -qq && apt-get install -y -qq tmux)  # uav top's tests
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/uav demo --vehicles 2 --speedup 4 --out demo-out

# two workers: most integration tests wait on simulated flight, so they overlap well
test: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not slow"

# every test, the slow ones too (a 60 s link down, a chaos run, ...)
test-all: $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadgroup

lint: $(STAMP)
	$(BIN)/ruff check fabric vehicles agents tests
	$(BIN)/ruff format --check fabric vehicles agents tests
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/uav bench latency --agents 1,4,12 --messages 33

clean:
	rm -rf $(VENV) demo-out .pytest_cache .mypy_cache .ruff_cache
