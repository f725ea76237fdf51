# evade — the two commands a new user needs: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.stamp-$(shell cksum pyproject.toml | cut -d' ' -f1)

.PHONY: run test test-fast bench lint clean venv fuzz

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade --quiet pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@rm -f $(VENV)/.stamp-*
	@touch $@

run: $(STAMP)
	$(BIN)/evade reproduce --profile quick

TEST_WORKERS ?= 2

test: $(STAMP)  # the whole suite, as CI runs it (tiers: tests/conftest.py, docs/testing.md)
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup

test-fast: $(STAMP)  # the edit loop: no child process, no socket (a test that opens one fails)
	EVADE_TEST_FAST=1 $(BIN)/python -m pytest -m "not process and not network" -q

fuzz: $(STAMP)  # >= 1 M frames at the emulator, >= 100 k at the HIL simulator; summary at the end
	$(BIN)/python scripts/fuzz.py --emulator-frames 1000000 --hil-frames 100000 --json runs/fuzz.json

bench: $(STAMP)
	$(BIN)/python -m benchmarks

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports
	$(BIN)/mypy common agent groundstation

clean:
	rm -rf $(VENV) runs .pytest_cache .ruff_cache
