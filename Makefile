# The README's two commands: `make demo` (a simulated swarm holding a formation) and
# `make test` (the whole suite). Both create .venv in the checkout on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= runs/demo

.PHONY: demo test lint typecheck check bench clean compose-up compose-down

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[all]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm sim --robots 4 --formation circle --duration 40 --out $(OUT)

test: $(STAMP) lint typecheck
	$(BIN)/python -m pytest -q -p no:cacheprovider

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

typecheck: $(STAMP)
	$(BIN)/mypy

# The simulated swarm in containers (deploy/README.md): ROBOTS=N regenerates the compose files.
compose-up: $(STAMP)
	$(BIN)/python deploy/compose.py up $(if $(ROBOTS),--robots $(ROBOTS))

compose-down:
	python3 deploy/compose.py down

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .mypy_cache .ruff_cache .pytest_cache
