# RoadAhead: set-up, tests and the demo. `make test` and `make demo` work on a fresh clone.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: venv test demo bench accuracy clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "make: $(PYTHON) not found (Python 3.11 is required)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e ".[test]"
	@touch $(STAMP)

test: venv
	$(BIN)/python -m pytest -q

# The embedded service on 127.0.0.1:8000 with a simulated fleet driven through it over HTTP;
# prints the map URL and a viewer token, and keeps serving until Ctrl-C.
demo: venv
	$(BIN)/roadahead demo --host 127.0.0.1 --port 8000

bench: venv
	$(BIN)/python benchmarks/bench_chain.py

accuracy: venv
	$(BIN)/python benchmarks/accuracy_table.py

clean:
	rm -rf $(VENV) out .pytest_cache
