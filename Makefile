# The README's two commands: `make demo` (a simulated swarm holding a formation) and
# `make test` (the whole suite). Both create .venv in the checkout on first use.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT ?= runs/demo

.PHONY: demo test lint typecheck check bench clean compose-up compose-down secure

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

# Certificates and per-member access rules for a swarm file (docs/security.md).
secure: $(STAMP)
	@if [ -z "$(CONFIG)" ] || [ -z "$(ROUTER_HOST)" ] || [ "$(origin OUT)" != "command line" ]; then \
	  echo "usage: make secure CONFIG=swarm.toml OUT=DIR ROUTER_HOST=mocap-pc.local" >&2; exit 2; fi
	$(BIN)/python deploy/zenoh/secure_init.py --config $(CONFIG) --out $(OUT) \
	  --router-host $(ROUTER_HOST)

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

clean:
	rm -rf $(VENV) runs .mypy_cache .ruff_cache .pytest_cache
