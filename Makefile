# Two entry points: `make run` (set up, then run the built-in default scenario)
# and `make test` (set up, then run every test).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup run test bench clean node

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -e '.[dev,plot]'
	touch $(STAMP)

setup: $(STAMP)

# The MCAP cross-check test reads recordings with the independent reader @mcap/core,
# which needs node and npm: install them from Debian when the machine lacks them.
node:
	@command -v npm >/dev/null 2>&1 || { apt-get update && apt-get install -y --no-install-recommends nodejs npm; }

run: $(STAMP)
	$(BIN)/reform run

test: $(STAMP) node
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/reform bench scale
	$(BIN)/reform bench table4 --quick

clean:
	rm -rf $(VENV) build *.egg-info
