# swarm-gcs: `make demo` flies the seed's 5-drone scenario, `make test` runs lint, types and tests.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-slow lint typecheck pytest bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm-gcs sim config/scenarios/seed_custom.toml

lint: $(STAMP)
	$(BIN)/ruff check flightmath gcs planner sim tests benchmarks
	$(BIN)/lint-imports

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest -q -m "not slow" --durations=30

# the long variants (a minute or more each): the fault flights beyond the first, the random
# fleets' properties at full size
test-slow: $(STAMP)
	$(BIN)/pytest -q -m slow

test: lint typecheck pytest

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_planner.py
	$(BIN)/python benchmarks/bench_sim.py

clean:
	rm -rf $(VENV) runs .pytest_cache .mypy_cache .ruff_cache
